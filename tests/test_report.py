"""``skillplan.report.Report``: the one result kind of the tasks and of ``solve``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from skillplan.report import Report


def test_to_json_is_the_report_as_json():
    """Plain values round-trip; arrays become lists; non-finite floats become strings."""
    report = Report(seed=3, steps=[{"skill": "push", "params": [0.5, -1.0]}], ok=True)
    assert json.loads(report.to_json()) == json.loads(json.dumps(report))
    assert report.to_json().endswith("\n")
    odd = Report(mean=np.array([1.0, 2.5]), kl=math.inf, cost=-math.inf)
    assert json.loads(odd.to_json()) == {"mean": [1.0, 2.5], "kl": "inf", "cost": "-inf"}


def test_write_is_atomic_and_reads_back(tmp_path: Path):
    """The file holds to_json; a failed write leaves the old file and no temp file."""
    path = tmp_path / "out" / "report.json"
    Report(a=1).write(path)
    assert json.loads(path.read_text()) == {"a": 1}
    with pytest.raises(TypeError):
        Report(a=object()).write(path)
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]


def test_a_report_is_a_dict():
    """Reads and comparisons as a dict (the reproduce rows index it by key)."""
    report = Report({"x": 1})
    report["y"] = 2
    assert report == {"x": 1, "y": 2} and isinstance(report, dict)

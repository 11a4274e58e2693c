"""``check_task``: the conformance check every task's tests call (cf. Gymnasium's check_env)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from types import ModuleType
from typing import Any

from skillplan.report import Report

TIME_KEYS = ("wall_time_s", "time", "_s_")


def _strip_times(value: Any) -> Any:
    if isinstance(value, dict):
        return {
            k: _strip_times(v)
            for k, v in value.items()
            if not any(t in k for t in TIME_KEYS) and not k.endswith("_s")
        }
    if isinstance(value, list):
        return [_strip_times(v) for v in value]
    return value


def check_task(module: ModuleType, config: Any, required: tuple[str, ...], seed: int = 0) -> dict:
    """Run ``module.run(config, seed=seed)`` twice and check the task contract.

    Checks: the config is a dataclass; the report is a :class:`Report` whose
    ``to_json`` is the report's JSON; it is JSON-serialisable, holds the
    ``required`` keys, ``seed`` and ``config``; the same seed gives the same report
    (wall-clock fields excluded). Returns the report for task-specific assertions.
    """
    assert dataclasses.is_dataclass(config)
    report = module.run(config, seed=seed)
    assert isinstance(report, Report)
    text = json.dumps(report)
    assert json.loads(report.to_json()) == json.loads(text)
    missing = [k for k in (*required, "seed", "config", "wall_time_s") if k not in report]
    assert not missing, f"report lacks {missing}"
    assert report["seed"] == seed
    again = module.run(config, seed=seed)
    assert _strip_times(json.loads(text)) == _strip_times(json.loads(json.dumps(again))), (
        "same seed gave a different report"
    )
    return report


CLI_ERRORS_SCRIPT = """
import contextlib, io, json, sys
from skillplan.cli import main
out = []
for args in {cases!r}:
    sys.argv = ["skillplan", *{command!r}, *args]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code
    out.append([code, err.getvalue()])
print(json.dumps(out))
"""


def check_cli_errors(command: list[str], cases: list[list[str]]) -> None:
    """Each bad-input ``cases`` entry of ``skillplan *command`` exits 2 with one stderr line.

    Runs the real console entry point (``skillplan.cli.main``) in one subprocess.
    """
    script = CLI_ERRORS_SCRIPT.format(cases=cases, command=command)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    for (code, err), args in zip(results, cases, strict=True):
        assert code == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("skillplan: error:"), (args, err)

"""Ctrl-C (SIGINT) and SIGTERM during ``collect``, ``train`` and ``solve``: exit 130, one
line on stderr, no traceback, no output written and no temp file left behind.

Each test starts the real console entry point as a subprocess, waits until its
progress bar shows that the work has started, sends the signal and checks what
is on disk afterwards.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skillplan._paths import DATA_DIR

CLI = [sys.executable, "-c", "from skillplan.cli import main; main()"]
SAMPLE = DATA_DIR / "push-sample"
SIGNALS = [signal.SIGINT, signal.SIGTERM]
BAR = re.compile(r"\d+%\|")
"""A tqdm bar: what the tests wait for (the work has started), then leave out of the lines."""


def interrupt(args: list[str], sig: signal.Signals, started: float = 60) -> tuple[int, str]:
    """Run ``skillplan *args``, send ``sig`` once a progress bar is on stderr; (code, stderr)."""
    proc = subprocess.Popen([*CLI, *args], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    assert proc.stderr is not None
    seen = b""
    deadline = time.monotonic() + started
    while not BAR.search(seen.decode(errors="replace")):
        chunk = proc.stderr.read1(4096)  # type: ignore[attr-defined]
        assert chunk and time.monotonic() < deadline, f"no progress bar: {seen!r}"
        seen += chunk
    time.sleep(0.5)  # past the bar's first draw (a bar interrupted inside tqdm's __init__
    proc.send_signal(sig)  # cannot be closed: the message would follow it on its line)
    _, rest = proc.communicate(timeout=30)
    return proc.returncode, (seen + rest).decode()


def messages(stderr: str) -> list[str]:
    """The stderr lines that are not (redrawn or cleared) progress bars: tqdm clears a
    nested bar with spaces and a cursor-up escape, which are left out too."""
    text = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", stderr)
    return [s.strip() for s in re.split(r"[\r\n]", text) if s.strip() and not BAR.search(s)]


def check_interrupted(code: int, stderr: str, sig: signal.Signals) -> None:
    assert code == 130, (sig, code, stderr)
    assert "Traceback" not in stderr, stderr
    assert messages(stderr) == ["skillplan: interrupted; unfinished outputs were not written"], (
        stderr
    )


def temp_files(*folders: Path) -> list[Path]:
    return [p for folder in folders for p in folder.rglob("*.tmp")]


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_interrupted_collect_keeps_only_finished_shards(tmp_path: Path, sig: signal.Signals):
    """The dataset directory holds the shards finished before the signal in a valid manifest
    (``--resume`` continues it): all but perhaps the last one written, whose entry the
    signal can beat (a complete, checksummed file that ``--resume`` adopts, as after a
    kill); the report is not written."""
    out, report = tmp_path / "ds", tmp_path / "report.json"
    args = ["collect", "--out", str(out), "--pushes", "2000", "--shard-size", "5"]
    code, stderr = interrupt([*args, "--workers", "2", "--json", str(report)], sig)
    check_interrupted(code, stderr, sig)
    assert not report.exists() and not temp_files(tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    listed = {entry["name"] for entry in manifest["shards"]}
    written = {p.name for p in out.glob("shard-*.npz")}
    assert listed <= written and len(written - listed) <= 1, (listed, written)
    assert len(written) < 400  # interrupted well before the end


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_interrupted_train_writes_no_checkpoint(tmp_path: Path, sig: signal.Signals):
    config = tmp_path / "long.toml"
    config.write_text("[training]\nepochs = 100000\nbatch_size = 256\npatience = 100000\n")
    out, report = tmp_path / "models" / "m.safetensors", tmp_path / "report.json"
    args = ["train", "--data", str(SAMPLE), "--config", str(config), "--out", str(out)]
    code, stderr = interrupt([*args, "--json", str(report)], sig)
    check_interrupted(code, stderr, sig)
    assert not report.exists() and not out.exists() and not out.with_suffix(".json").exists()
    assert not temp_files(tmp_path)


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_interrupted_solve_writes_no_report_recording_or_figure(
    tmp_path: Path, sig: signal.Signals
):
    outputs = {opt: tmp_path / name for opt, name in [("--json", "r.json"), ("--rerun", "s.rrd")]}
    outputs["--figure"] = tmp_path / "s.png"
    args = ["solve", "--reduced", "--execute", "50", "--max-steps", "2"]
    code, stderr = interrupt([*args, *(str(x) for kv in outputs.items() for x in kv)], sig)
    check_interrupted(code, stderr, sig)
    assert not any(path.exists() for path in outputs.values())
    assert not list(tmp_path.iterdir())  # no temp file either

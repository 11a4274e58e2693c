"""Training: configs, early stopping, determinism, the CLI end to end, bad input."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import skillplan.cli  # registers collect
import skillplan.cli.train  # noqa: F401 - registers train
from skillplan._paths import TRAINING_DIR
from skillplan.cli.common import app
from skillplan.skills.data.dataset import DatasetError, manifest_digest
from skillplan.skills.data.loader import load_dataset
from skillplan.skills.model.checkpoint import load_model
from skillplan.skills.model.networks import ModelSpec
from skillplan.skills.model.train import TrainConfig, load_config, tipping_height, train

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "push-sample"
TINY = ROOT / "training" / "tiny.toml"
SMALL = ModelSpec(kind="mdn", components=2, hidden=(32, 32))
FAST = TrainConfig(epochs=3, batch_size=256, patience=2, samples=10, sim_repeats=0)
CLI = [sys.executable, "-c", "import skillplan.cli.train; from skillplan.cli import main; main()"]


def test_shipped_configs_parse():
    for name, kind in (("mdn2", "mdn"), ("mdn1", "mdn"), ("regressor", "regressor")):
        options, config = load_config(ROOT / "training" / f"{name}.toml")
        spec = ModelSpec(kind=kind, components=2 if name == "mdn2" else 1, **options)
        assert spec.hidden == (256, 256) and config.epochs >= 100
    assert load_config(None) == ({}, TrainConfig())


def test_config_errors_are_named(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[training]\nepochs = 5\nlearnin_rate = 0.1\n")
    with pytest.raises(ValueError, match=r"toml: unknown \[training\] keys \[.learnin_rate.\]"):
        load_config(bad)
    bad.write_text("[optimiser]\nlr = 1\n")
    with pytest.raises(ValueError, match="unknown tables"):
        load_config(bad)
    bad.write_text("[training\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match=r"unknown training config 'mdn9'; shipped: .*mdn3"):
        load_config("mdn9")
    with pytest.raises(ValueError, match="epochs must be a positive integer"):
        TrainConfig(epochs=0)


def test_shipped_configs_resolve_by_name_from_any_directory(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    by_name = load_config("mdn3")
    assert by_name == load_config(TRAINING_DIR / "mdn3.toml")
    assert by_name[0]["hidden"] == (256, 256)
    with pytest.raises(ValueError, match=r"did you mean --config tiny\?"):
        load_config("training/tiny.toml")


def test_tipping_height_is_the_quantile_of_toppling_heights():
    data = load_dataset(SAMPLE)
    toppled = ~data.noop & (data.initial_resting == 0) & (data.final_resting > 0)
    h = data.push_height[toppled].double().numpy()
    assert tipping_height(data, 0.05) == pytest.approx(np.quantile(h, 0.05))


def test_training_is_deterministic_and_keeps_the_best_epoch():
    model_a, report = train(SAMPLE, SMALL, FAST, seed=3)
    model_b, _ = train(SAMPLE, SMALL, FAST, seed=3)
    for key, value in model_a.state_dict().items():
        assert torch.equal(value, model_b.state_dict()[key]), key
    history = report["monitor_history"]
    assert report["metrics"]["monitor_loss"] == min(history)
    assert report["best_epoch"] == 1 + int(np.argmin(history))
    assert report["epochs_run"] <= report["best_epoch"] + FAST.patience
    data = load_dataset(SAMPLE, "train")
    assert report["dataset"]["train_rows"] + report["dataset"]["monitor_rows"] == len(data)
    assert report["dataset"]["manifest_sha256"] == manifest_digest(SAMPLE)
    assert report["e3"]["low"]["pushes"] > 0 and report["val_nll"] is not None


def test_collect_then_train_through_the_cli(tmp_path: Path):
    runner = CliRunner()
    data = tmp_path / "push"
    result = runner.invoke(
        app,
        [
            *("collect", "--out", str(data), "--pushes", "40", "--shard-size", "4"),
            *("--workers", "1", "--no-progress", "--seed", "2"),
        ],
    )
    assert result.exit_code == 0, result.output
    out = tmp_path / "models" / "m.safetensors"
    args = ["train", "--data", str(data), "--config", str(TINY), "--out", str(out)]
    result = runner.invoke(app, [*args, "--no-progress", "--json", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    card = json.loads(out.with_suffix(".json").read_text())
    assert card == json.loads((tmp_path / "r.json").read_text())
    assert card["dataset"]["manifest_sha256"] == manifest_digest(data)
    assert card["commands"]["collect"] == (
        f"skillplan collect --out {data} --pushes 40 --shard-size 4 --noops 5 --pusher ee --seed 2"
    )
    assert card["commands"]["train"].startswith(f"skillplan train --data {data} --model mdn")
    model = load_model(out, kind="mdn")
    assert model.spec.components == 3  # the shipped architecture when --components is not given
    assert "--components 3" in card["commands"]["train"]
    # the regressor through the same command
    reg = tmp_path / "reg.safetensors"
    args = ["train", "--data", str(data), "--model", "regressor", "--config", str(TINY)]
    result = runner.invoke(app, [*args, "--out", str(reg), "--no-progress"])
    assert result.exit_code == 0, result.output
    reg_card = json.loads(reg.with_suffix(".json").read_text())
    assert reg_card["model"] == "regressor" and reg_card["val_nll"] is None  # no density
    assert np.isfinite(reg_card["metrics"]["val_loss"])


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "train", *args], capture_output=True, text=True, timeout=120)


def test_bad_input_exits_2_with_one_line(tmp_path: Path):
    out = tmp_path / "m.safetensors"
    zero = tmp_path / "zero.toml"
    zero.write_text("[training]\nepochs = 0\n")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "manifest.json").write_text('{"format": "something-else"}')
    corrupt = Path(shutil.copytree(SAMPLE, tmp_path / "corrupt"))
    shard = corrupt / "shard-00003.npz"
    shard.write_bytes(shard.read_bytes()[:-10] + b"0123456789")
    cases = {
        "epochs must be a positive integer": ["--data", str(SAMPLE), "--config", str(zero)],
        "holds no manifest.json": ["--data", str(tmp_path / "missing")],
        "is not a skillplan-push-dataset manifest": ["--data", str(foreign)],
        "shard shard-00003.npz is corrupt": ["--data", str(corrupt), "--config", str(TINY)],
        "unknown model 'gp'": ["--data", str(SAMPLE), "--model", "gp"],
    }
    runner = CliRunner()
    for message, args in cases.items():  # in process: the ValueError that main() reports
        result = runner.invoke(app, ["train", *args, "--out", str(out), "--no-progress"])
        assert isinstance(result.exception, ValueError), (message, result.output)
        assert message in str(result.exception) and "\n" not in str(result.exception)
        assert not out.exists()
    # and through the console entry point: exit code 2 and one line on stderr
    result = run_cli(*cases["epochs must be a positive integer"], "--out", str(out))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "epochs must be a positive integer" in lines[0]
    assert not out.exists()


def test_existing_output_is_not_overwritten(tmp_path: Path):
    out = tmp_path / "m.safetensors"
    out.write_bytes(b"precious")
    args = ["train", "--data", str(SAMPLE), "--out", str(out), "--no-progress"]
    result = CliRunner().invoke(app, args)
    assert isinstance(result.exception, ValueError)
    assert "exists; pass --force" in str(result.exception)
    assert out.read_bytes() == b"precious" and not out.with_suffix(".json").exists()


def test_corrupt_dataset_error_is_the_dataset_modules():
    with pytest.raises(DatasetError, match=r"holds no manifest\.json"):
        train(ROOT / "no-such-dataset", SMALL, FAST)


def test_the_cards_collect_command_regenerates_a_focused_dataset(tmp_path: Path):
    import shlex

    from skillplan.cli.train import collect_command
    from skillplan.skills.data.dataset import read_manifest

    runner = CliRunner()
    first, second = tmp_path / "a", tmp_path / "b"
    args = ["collect", "--out", str(first), "--pushes", "12", "--shard-size", "6"]
    result = runner.invoke(app, [*args, "--focus", "0.5", "--workers", "1", "--no-progress"])
    assert result.exit_code == 0, result.output
    command = collect_command(read_manifest(first), second)
    assert command.endswith("--focus 0.5")
    argv = shlex.split(command)[1:]  # drop the program name
    result = runner.invoke(app, [*argv, "--workers", "1", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert read_manifest(second)["fingerprint"] == read_manifest(first)["fingerprint"]
    assert (second / "shard-00000.npz").read_bytes() == (first / "shard-00000.npz").read_bytes()


def test_the_evaluation_after_the_epochs_shows_its_phases(tmp_path: Path):
    """The bar over the epochs is followed by one over the E.3 evaluation's simulations."""
    out = tmp_path / "m.safetensors"
    result = run_cli("--data", str(SAMPLE), "--config", str(TINY), "--out", str(out))
    assert result.returncode == 0, result.stderr
    shown = result.stderr.replace("\r", "\n")
    assert "evaluate E.3 classes (re-executing middle pushes):" in shown
    assert re.search(r"evaluate fresh middle pushes \(PyBullet\): [1-9]\d* simulated pushes", shown)
    assert result.stdout.splitlines()[1] == f"checkpoint {out}, card {out.with_suffix('.json')}"


def test_a_dataset_in_which_nothing_toppled_skips_the_e3_comparison():
    """Without a toppling push the E.3 classes do not exist: the card says so, and the
    held-out losses are those of the whole split in one batch."""
    import dataclasses

    from skillplan.skills.model.evaluate import NO_TOPPLE, evaluate
    from skillplan.skills.model.fit import fit, load_training_data

    data = load_training_data(SAMPLE)
    toppled = ~data.train.noop & (data.train.initial_resting == 0) & (data.train.final_resting > 0)
    assert bool(toppled.any())  # the sample does topple, so the subset below changes it
    upright = dataclasses.replace(data, train=data.train.subset(~toppled))
    fitted = fit(upright, SMALL, FAST, seed=0)
    result = evaluate(fitted, upright, FAST, seed=0)
    assert result.tipping_height_m is None
    assert result.e3 == {"middle": NO_TOPPLE} and result.fresh == NO_TOPPLE
    held = data.heldout
    with torch.no_grad():
        whole = fitted.model.loss(held.initial_pose, held.push, held.final_pose)
    assert result.metrics["val_loss"] == pytest.approx(float(whole), rel=1e-6)
    assert result.metrics["val_nll"] == result.metrics["val_loss"]
    assert result.metrics["monitor_loss"] == min(fitted.history)

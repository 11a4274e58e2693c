"""Hostile input (issue 17): every case is refused with one line, exit code 2, no traceback.

One test per class of input (outputs, weights, manifests, training configs, sizes,
scenes, small flags, the Python API), each parametrised over several cases. The
command-line cases run the real entry point in process (``skillplan.cli.main``)
with a pre-existing ``--json`` report that must come out byte for byte untouched.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from skillplan._paths import DATA_DIR, SCENES_DIR, TRAINING_DIR
from skillplan.cli import main
from skillplan.skills.model.checkpoint import card_path, load_model

SAMPLE = DATA_DIR / "push-sample"
MODEL = DATA_DIR / "models" / "push-mdn3.safetensors"
TINY = TRAINING_DIR / "tiny.toml"
PRECIOUS = b"an earlier report"


def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str):
    """``skillplan ARGS`` through the console entry point: ``(exit code, stderr lines)``."""
    monkeypatch.setattr(sys, "argv", ["skillplan", *args])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main()
    return exit_info.value.code, capsys.readouterr().err.strip().splitlines()


def assert_refused(monkeypatch, capsys, tmp_path: Path, args: list[str], message: str) -> None:
    """Exit 2, one line naming ``message``, no traceback, the earlier report untouched."""
    report = tmp_path / "earlier.json"
    report.write_bytes(PRECIOUS)
    extra = [] if "--json" in args else ["--json", str(report)]
    code, lines = run_cli(monkeypatch, capsys, *args, *extra)
    assert code == 2, (args, lines)
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert lines[0].startswith("skillplan: error: ") and message in lines[0], lines
    assert report.read_bytes() == PRECIOUS


# -- 1. outputs ---------------------------------------------------------------------------


def _outputs_cases(tmp: Path) -> dict[str, tuple[list[str], str, Path]]:
    """name -> (args, message, the pre-existing file that must survive)."""
    m, j = tmp / "m.safetensors", tmp / "same.json"
    train = ["train", "--data", str(SAMPLE), "--config", str(TINY), "--no-progress"]
    solve = ["solve", "--reduced", "--no-progress"]
    return {
        "train --json = --out": (
            [*train, "--out", str(m), "--json", str(m), "--force"],
            "name the same file",
            m,
        ),
        "train --json = the card": (
            [*train, "--out", str(m), "--json", str(tmp / "m.json"), "--force"],
            "the card of --out and --json name the same file",
            tmp / "m.json",
        ),
        "solve --json = --rerun": (
            [*solve, "--json", str(j), "--rerun", str(j)],
            "--json and --rerun name the same file",
            j,
        ),
        "solve --json = --figure": (
            [*solve, "--json", str(j), "--figure", str(tmp / "." / j.name)],
            "--json and --figure name the same file",
            j,
        ),
        "plan ball --json = --figure": (
            ["plan", "ball", "--reduced", "--json", str(j), "--figure", str(j)],
            "--json and --figure name the same file",
            j,
        ),
        "collect --json inside --out": (
            ["collect", "--out", str(tmp), "--pushes", "3", "--json", str(tmp / "same.json")],
            "is inside --out",
            j,
        ),
        "--json is a directory": (
            ["bench", "core", "--quick", "--json", str(tmp / "adir")],
            "is a directory",
            j,
        ),
        "--json where nothing can be written": (
            ["plan", "ball", "--reduced", "--json", "/proc/skillplan-report.json"],
            "cannot write in /proc",
            j,
        ),
        "--figure under a file": (
            [*solve, "--figure", str(j / "plan.png")],
            "is not a directory",
            j,
        ),
    }


@pytest.mark.parametrize("case", list(_outputs_cases(Path("/x"))))
def test_two_outputs_on_one_path_or_an_unwritable_one_are_refused_before_work(
    monkeypatch, capsys, tmp_path: Path, case: str
):
    (tmp_path / "adir").mkdir()
    args, message, kept = _outputs_cases(tmp_path)[case]
    for path in {kept, tmp_path / "m.safetensors", tmp_path / "m.json", tmp_path / "same.json"}:
        path.write_bytes(PRECIOUS)
    before = {p.name for p in tmp_path.iterdir()}
    assert_refused(monkeypatch, capsys, tmp_path, args, message)
    assert kept.read_bytes() == PRECIOUS
    assert {p.name for p in tmp_path.iterdir()} == before | {"earlier.json"}  # nothing new


def test_stale_temp_files_beside_an_output_are_removed(tmp_path: Path):
    from skillplan.cli.common import check_outputs

    out = tmp_path / "r.json"
    ours = [tmp_path / ".r.json.abcd_123.tmp", tmp_path / f".r.json.{'0' * 32}.tmp"]
    theirs = [tmp_path / ".r.json.notours.tmp", tmp_path / ".other.json.abcd_123.tmp"]
    for p in ours + theirs:
        p.write_text("x")
    check_outputs({"--json": out})
    assert not any(p.exists() for p in ours) and all(p.exists() for p in theirs)


# -- 2. weights and cards -----------------------------------------------------------------


def _copy_model(tmp: Path) -> Path:
    path = tmp / "model.safetensors"
    shutil.copy(MODEL, path)
    shutil.copy(card_path(MODEL), card_path(path))
    return path


def _rewrite(path: Path, edit: Callable[[dict[str, torch.Tensor]], None], meta=None) -> None:
    """Re-save the tensors after ``edit``, with the card's sha256 updated (a valid pair)."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save

    tensors = load_file(str(path))
    with safe_open(str(path), framework="pt") as f:
        metadata = f.metadata()
    edit(tensors)
    data = save(tensors, metadata=meta(metadata) if meta else metadata)
    path.write_bytes(data)
    card = json.loads(card_path(path).read_text())
    card["weights_sha256"] = hashlib.sha256(data).hexdigest()
    card_path(path).write_text(json.dumps(card))


def _flip_tensor_bytes(path: Path) -> None:
    data = bytearray(path.read_bytes())
    header = 8 + int.from_bytes(data[:8], "little")  # the JSON header stays valid
    rng = np.random.default_rng(0)
    for i in rng.choice(np.arange(header, len(data)), size=1000, replace=False):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit_card(key: str, value):
    def edit(path: Path) -> None:
        card = json.loads(card_path(path).read_text())
        if value is None:
            del card[key]
        else:
            card[key] = value
        card_path(path).write_text(json.dumps(card))

    return edit


def _nan_weights(t):
    t["net.2.weight"][0, 0] = float("nan")


def _zero_std(t):
    t["input_std"][3] = 0.0


def _drop_floor(meta):
    spec = json.loads(meta["spec"])
    del spec["min_translation_std"]
    return {**meta, "spec": json.dumps(spec)}


WEIGHTS = {
    "1000 flipped tensor bytes": (_flip_tensor_bytes, "sha256 differs from weights_sha256"),
    "NaN weights": (lambda p: _rewrite(p, _nan_weights), "tensor net.2.weight holds NaN"),
    "input_std = 0": (lambda p: _rewrite(p, _zero_std), "input_std must be positive"),
    "spec without a std floor": (
        lambda p: _rewrite(p, lambda t: None, _drop_floor),
        "missing ['min_translation_std']",
    ),
    "spec a list": (
        lambda p: _rewrite(p, lambda t: None, lambda meta: {**meta, "spec": "[1, 2]"}),
        "not a model architecture: a list",
    ),
    "spec a string": (
        lambda p: _rewrite(p, lambda t: None, lambda meta: {**meta, "spec": '"mdn"'}),
        "not a model architecture: a str",
    ),
    "card without weights_sha256": (_edit_card("weights_sha256", None), "has no weights_sha256"),
    "card with a bad sha256": (_edit_card("weights_sha256", 12), "must be 64 hex digits"),
    "card mesh_sha256 an int": (
        _edit_card("object", {"mesh_sha256": 5}),
        "does not say which object",
    ),
    "card a list": (lambda p: card_path(p).write_text("[1, 2]"), "must hold a JSON object"),
    "card not UTF-8": (
        lambda p: card_path(p).write_bytes(b"\xff\xfe{}"),
        "model.json is not UTF-8",
    ),
    "no checkpoint": (lambda p: p.unlink(), "model.safetensors does not exist"),
}


@pytest.mark.parametrize("case", list(WEIGHTS))
def test_corrupt_or_inconsistent_models_are_refused(monkeypatch, capsys, tmp_path, case):
    path = _copy_model(tmp_path)
    corrupt, message = WEIGHTS[case]
    corrupt(path)
    args = ["solve", "--reduced", "--no-progress", "--model", str(path)]
    assert_refused(monkeypatch, capsys, tmp_path, args, message)


def test_the_shipped_card_holds_the_shipped_weights_checksum():
    card = json.loads(card_path(MODEL).read_text())
    assert card["weights_sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()
    load_model(MODEL, kind="mdn")  # verifies it


# -- 3. manifests and shards --------------------------------------------------------------


def _manifest_edit(edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / "manifest.json"
        manifest = json.loads(path.read_text())
        edit(manifest)
        path.write_text(json.dumps(manifest))

    return apply


def _relabel(m: dict) -> None:
    entry = next(e for e in m["shards"] if e["split"] == "val")
    entry["split"] = "train"


def _nan_column(root: Path) -> None:
    """A shard with a NaN pose whose manifest sha256 is updated (so the checksum passes)."""
    path = root / "shard-00002.npz"
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["final_pose"][4, 0] = np.nan
    np.savez(path, **arrays)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    _manifest_edit(lambda m: m["shards"][2].update(sha256=digest))(root)


MANIFESTS = {
    "dropped entry": (_manifest_edit(lambda m: m["shards"].pop(4)), "does not list shard 4"),
    "duplicated entry": (
        _manifest_edit(lambda m: m["shards"].insert(3, m["shards"][2])),
        "lists shard 2 twice",
    ),
    "relabelled split": (_manifest_edit(_relabel), "has split 'train', expected 'val'"),
    "stray shard file": (
        lambda r: shutil.copy(r / "shard-00000.npz", r / "shard-00012.npz"),
        "shard-00012.npz is not listed",
    ),
    "entry without name": (
        _manifest_edit(lambda m: m["shards"][0].pop("name")),
        "missing manifest shards[0] keys ['name']",
    ),
    "shards not a list": (
        _manifest_edit(lambda m: m.update(shards={"a": 1})),
        "shards must be a list",
    ),
    "row count edited": (
        _manifest_edit(lambda m: m["shards"][1].update(rows=149)),
        "shard 1 has rows 149, expected 150",
    ),
    "NaN column": (_nan_column, "column final_pose holds NaN or inf"),
    "manifest NaN": (
        lambda r: (r / "manifest.json").write_text('{"format": NaN}'),
        "NaN is not a JSON number",
    ),
}


@pytest.mark.parametrize("case", list(MANIFESTS))
def test_a_manifest_that_disagrees_with_its_shards_is_refused(monkeypatch, capsys, tmp_path, case):
    data = Path(shutil.copytree(SAMPLE, tmp_path / "data"))
    edit, message = MANIFESTS[case]
    edit(data)
    out = tmp_path / "m.safetensors"
    args = ["train", "--data", str(data), "--config", str(TINY), "--out", str(out)]
    assert_refused(monkeypatch, capsys, tmp_path, [*args, "--no-progress"], message)
    assert not out.exists() and not card_path(out).exists()


# -- 4. training configs ------------------------------------------------------------------

CONFIGS = {
    "learning_rate = inf": ("[training]\nlearning_rate = inf\n", "learning_rate must be finite"),
    "grad_clip = nan": ("[training]\ngrad_clip = nan\n", "grad_clip must be finite"),
    "noop_weight = inf": ("[training]\nnoop_weight = inf\n", "noop_weight must be finite"),
    "min_translation_std = nan": (
        "[model]\nmin_translation_std = nan\n",
        "[model] min_translation_std must be finite",
    ),
    "string learning rate": (
        '[training]\nlearning_rate = "fast"\n',
        "[training] learning_rate must be a number",
    ),
    "string monitor_fraction": (
        '[training]\nmonitor_fraction = "a tenth"\n',
        "[training] monitor_fraction must be a number",
    ),
    "hidden = 5": ("[model]\nhidden = 5\n", "[model] hidden must be a list"),
    "training = 5": ("training = 5\n", "training must be a table"),
    "fractional epochs": ("[training]\nepochs = 2.5\n", "[training] epochs must be an integer"),
    "hidden = [1e5, 1e5]": ("[model]\nhidden = [1e5, 1e5]\n", "parameters, more than"),
}


@pytest.mark.parametrize("case", list(CONFIGS))
def test_nonsensical_training_configs_are_refused_when_loaded(monkeypatch, capsys, tmp_path, case):
    text, message = CONFIGS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "m.safetensors"
    args = ["train", "--data", str(SAMPLE), "--config", str(config), "--out", str(out)]
    assert_refused(monkeypatch, capsys, tmp_path, args, f"training config {config}: ")
    assert_refused(monkeypatch, capsys, tmp_path, args, message)
    assert not out.exists()


# -- 5. sizes that cannot fit -------------------------------------------------------------


def _scene_with(tmp: Path, old: str, new: str) -> str:
    text = (SCENES_DIR / "cabinet-tall.toml").read_text()
    assert old in text
    path = tmp / "scene.toml"
    path.write_text(text.replace(old, new))
    return str(path)


SIZES = {
    "collect --pushes 1e12": (
        lambda t: ["collect", "--out", str(t / "d"), "--pushes", str(10**12)],
        "rows exceed 1e+08",
    ),
    "collect --noops 1e9": (
        lambda t: ["collect", "--out", str(t / "d"), "--pushes", "10", "--noops", str(10**9)],
        "rows exceed 1e+08",
    ),
    "collect shard rows": (
        lambda t: ["collect", "--out", str(t / "d"), "--pushes", "200", "--noops", "9999"],
        "per shard",
    ),
    "train --components 1e6": (
        lambda t: (
            [
                *("train", "--data", str(SAMPLE), "--components", str(10**6)),
                *("--out", str(t / "m.safetensors")),
            ]
        ),
        "parameters, more than",
    ),
    "solve --particles 1e9": (lambda t: ["solve", "--particles", str(10**9)], "exceeds 1048576"),
    "solve --execute 1e9": (lambda t: ["solve", "--execute", str(10**9)], "execute must be"),
    "plan ball --rollouts 1e12": (
        lambda t: ["plan", "ball", "--rollouts", str(10**12)],
        "rollouts must lie in [2, 100000]",
    ),
    "scene samples = 1e8": (
        lambda t: ["solve", "--scene", _scene_with(t, "samples = 3000", "samples = 100000000")],
        "[goal] samples must lie in",
    ),
}


@pytest.mark.parametrize("case", list(SIZES))
def test_sizes_that_cannot_fit_are_refused_up_front(monkeypatch, capsys, tmp_path, case):
    make, message = SIZES[case]
    assert_refused(monkeypatch, capsys, tmp_path, [*make(tmp_path), "--no-progress"], message)
    assert not (tmp_path / "d").exists() and not (tmp_path / "m.safetensors").exists()


# -- 6. scenes ----------------------------------------------------------------------------

SCENES = {
    "NaN depth": (("depth = 0.40", "depth = nan"), "[cabinet] depth must be finite"),
    "inf width": (("width = 0.50", "width = inf"), "[cabinet] width must be finite"),
    "depth 1e6": (("depth = 0.40", "depth = 1e6"), "[cabinet] depth must lie in"),
    "width 1e300": (("width = 0.50", "width = 1e300"), "[cabinet] width must lie in"),
    "object at x = 1e9": (
        ("position = [0.66, 0.0]", "position = [1e9, 0.0]"),
        "[object] position must lie in",
    ),
    "object behind the cabinet": (
        ("position = [0.66, 0.0]", "position = [1.5, 0.0]"),
        "beside or behind the cabinet",
    ),
    "NaN goal std": (
        ("position_std = [0.08, 0.12]", "position_std = [nan, 0.12]"),
        "[goal] position_std must be finite",
    ),
    "a directory": (None, "is a directory"),
}


@pytest.mark.parametrize("case", list(SCENES))
def test_nonfinite_and_implausible_scenes_are_refused_by_file_and_key(
    monkeypatch, capsys, tmp_path, case
):
    edit, message = SCENES[case]
    if edit is None:
        scene = str(tmp_path / "scene.toml")
        Path(scene).mkdir()
    else:
        scene = _scene_with(tmp_path, *edit)
    args = ["solve", "--reduced", "--no-progress", "--scene", scene]
    assert_refused(monkeypatch, capsys, tmp_path, args, message)


def test_a_scene_with_a_utf8_byte_order_mark_loads(tmp_path: Path):
    from skillplan.skills.scenes.cabinet import load_scene

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + (SCENES_DIR / "cabinet-tall.toml").read_bytes())
    assert load_scene(path).width == load_scene("cabinet-tall").width


# -- 7. small flags -----------------------------------------------------------------------

FLAGS = {
    "solve --seed 2^64": (["solve", "--seed", str(2**64)], "--seed must be an integer in"),
    "solve --seed -1": (["solve", "--seed", "-1"], "--seed must be an integer in"),
    "train --seed -1": (
        ["train", "--data", str(SAMPLE), "--out", "/nonexistent/m.safetensors", "--seed", "-1"],
        "--seed must be an integer in",
    ),
    "solve --reduced --particles -5": (
        ["solve", "--reduced", "--particles", "-5"],
        "particles must be a positive integer",
    ),
    "--device meta": (["plan", "ball", "--device", "meta"], "unknown device 'meta'"),
    "--model nope.safetensors": (
        ["solve", "--model", "nope.safetensors"],
        "model checkpoint nope.safetensors does not exist",
    ),
    "--config nope": (
        ["train", "--data", str(SAMPLE), "--out", "/tmp/x.safetensors", "--config", "nope"],
        "unknown training config 'nope'",
    ),
}


@pytest.mark.parametrize("case", list(FLAGS))
def test_small_flag_mistakes_are_refused_in_one_line(monkeypatch, capsys, tmp_path, case):
    args, message = FLAGS[case]
    assert_refused(monkeypatch, capsys, tmp_path, [*args, "--no-progress"], message)


# -- 8. the Python API --------------------------------------------------------------------


def _api_cases() -> dict[str, tuple[Callable[[], object], str]]:
    from skillplan import losses
    from skillplan.distributions import Gaussian
    from skillplan.distributions.mixture import Mixture
    from skillplan.planning import Problem

    g2 = Gaussian(torch.zeros(2), torch.eye(2))
    g3 = Gaussian(torch.zeros(3), torch.eye(3))
    comps = Gaussian(torch.zeros(4, 2), torch.eye(2).expand(4, 2, 2))
    batch3 = Gaussian(torch.zeros(3, 2), torch.eye(2).expand(3, 2, 2))
    return {
        "log_prob of NaN": (lambda: g2.log_prob(torch.tensor([float("nan"), 0.0])), "value"),
        "log_prob of a wrong size": (lambda: g2.log_prob(torch.zeros(3)), "value"),
        "mixture log_prob of a wrong size": (
            lambda: Mixture(torch.ones(4), comps).log_prob(torch.zeros(3)),
            "value",
        ),
        "from_logits all -inf": (
            lambda: Mixture.from_logits(torch.full((4,), -torch.inf), comps),
            "logits",
        ),
        "mixture weights for other components": (
            lambda: Mixture(torch.ones(3), comps),
            "weights",
        ),
        "kl of different dimensions": (lambda: losses.kl_divergence(g2, g3), "event shapes"),
        "kl of mismatched batches": (
            lambda: losses.kl_divergence(comps, batch3),
            "batch shapes",
        ),
        "cross-entropy against a tensor": (
            lambda: losses.cross_entropy(g2, torch.zeros(2)),  # type: ignore[arg-type]
            "p must be a torch Distribution",
        ),
        "a plain callable as dynamics": (
            lambda: Problem(lambda x, u: x + u, g2, g2, horizon=3),  # type: ignore[arg-type]
            "dynamics must be a skillplan Dynamics",
        ),
    }


@pytest.mark.parametrize("case", list(_api_cases()))
def test_api_misuse_raises_value_or_type_error_naming_the_argument(case):
    call, name = _api_cases()[case]
    with pytest.raises((ValueError, TypeError), match=name):
        call()

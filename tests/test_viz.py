"""skillplan.viz: write recordings with every helper and read them back from disk."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import torch
from rerun.chunk import RrdReader

from skillplan import viz

ROW_ID = "rerun.controls.RowId"


def read_rrd(path: str | Path) -> dict[str, Any]:
    """Everything in an ``.rrd`` file, as plain Python, for assertions.

    Returns ``{"timelines": set of timeline names,
    "entities": {"/world/x": {"Points3D:positions": [row, ...], "step": [t, ...]}}}``
    where each component row is the list of instances logged in one call, and
    each timeline column (``step``, ``log_time`` as int ns) holds one value per row.
    Static rows have no timeline entries.
    """
    store = RrdReader(path).store()  # first recording store; needs the footer (clean close)
    timelines = {col.name for col in store.schema().index_columns()}
    entities: dict[str, dict[str, list[Any]]] = {}
    for chunk in store.stream().to_chunks():
        batch = chunk.to_record_batch()
        columns = entities.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name == ROW_ID:
                continue
            column = batch.column(name)
            if name in chunk.timeline_names:  # log_time is a ns timestamp: cast to int
                column = column.cast(pa.int64())
            columns.setdefault(name, []).extend(column.to_pylist())
    return {"timelines": timelines, "entities": entities}


@pytest.fixture(autouse=True)
def fake_home(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Path]:
    """Point HOME and the XDG dirs at an empty tmp dir and check rerun leaves it empty."""
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    for var in ("XDG_CONFIG_HOME", "XDG_CACHE_HOME", "XDG_DATA_HOME", "XDG_STATE_HOME"):
        monkeypatch.setenv(var, str(home / var.lower()))
    monkeypatch.delenv("RERUN", raising=False)
    yield home
    assert list(home.iterdir()) == [], "rerun wrote to the home directory"


def _spd(gen: torch.Generator, t: int, d: int) -> torch.Tensor:
    a = torch.randn(t, d, d, generator=gen, dtype=torch.float64)
    return a @ a.mT + 0.1 * torch.eye(d, dtype=torch.float64)


def _cube() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float32)
    f = np.array(
        [
            [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
            [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
        ]
    )  # fmt: skip
    return v, f


def _n(rows: list[Any]) -> list[int]:
    """Instances per row."""
    return [len(r) for r in rows]


@pytest.mark.parametrize("d", [2, 3])
def test_every_helper_round_trips(tmp_path: Path, d: int) -> None:
    gen = torch.Generator().manual_seed(d)
    t_len, p_len, n_obs = 6, 2 * d + 1, 3
    means = torch.randn(t_len, d, generator=gen)
    covs = _spd(gen, t_len, d)
    out = tmp_path / "run.rrd"
    with viz.open_recording(out) as rec:
        paths = {
            "obstacles": viz.log_spheres(
                rec, "obstacles", np.zeros((n_obs, d)), [0.5, 1.0, 2.0], static=True
            ),
            "goal": viz.log_box(rec, "goal/box", -torch.ones(d), torch.ones(d), static=True),
            "goal_gauss": viz.log_gaussian(
                rec, "goal/gaussian", torch.zeros(d), torch.eye(d), color=(0.0, 1.0, 0.0)
            ),
            "belief": viz.log_belief(rec, "belief", means, covs, color=(255, 0, 0), per_step=True),
            "sigma": viz.log_sigma_points(
                rec, "sigma_points", torch.randn(t_len, p_len, d, generator=gen), per_step=True
            ),
            "path": viz.log_path(rec, "plan", means.numpy(), color=[0, 0, 255]),
            "rollouts": viz.log_path(rec, "rollouts", torch.randn(4, t_len, d, generator=gen)),
            "samples": viz.log_points(
                rec, "goal/samples", torch.randn(10, d, generator=gen), radii=0.05
            ),
            "push": viz.log_arrows(rec, "push", torch.zeros(2, d), torch.ones(2, d)),
            "mesh": viz.log_mesh(
                rec, "robot/link0", *_cube(), transform=([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])
            ),
        }
        for t in range(3):
            rec.set_step(t)
            viz.log_scalar(rec, "cost", torch.tensor(10.0 - t))
            viz.log_transform(rec, "robot/link1", [t, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
        assert not out.exists(), "the destination appears only on close"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]

    data = read_rrd(out)
    ents = data["entities"]
    assert "step" in data["timelines"]
    assert paths["belief"] == "world/belief" and paths["goal"] == "world/goal/box"
    expected = {
        "/world/obstacles",
        "/world/goal/box",
        "/world/goal/gaussian",
        "/world/goal/samples",
        "/world/belief/mean",
        "/world/belief/ellipses",
        "/world/belief/per_step/mean",
        "/world/belief/per_step/ellipse",
        "/world/sigma_points",
        "/world/sigma_points/per_step",
        "/world/plan",
        "/world/rollouts",
        "/world/push",
        "/world/robot/link0",
        "/world/robot/link1",
        "/world/cost",
    }
    assert expected <= set(ents)
    assert all(e.startswith("/world/") for e in ents if not e.startswith("/__"))

    # Whole-trajectory belief: one strip of T means, T ellipses, logged at step 0.
    assert _n(ents["/world/belief/mean"]["LineStrips3D:strips"]) == [1]
    assert len(ents["/world/belief/mean"]["LineStrips3D:strips"][0][0]) == t_len
    ell = ents["/world/belief/ellipses"]
    assert _n(ell["Ellipsoids3D:half_sizes"]) == [t_len]
    assert _n(ell["Ellipsoids3D:quaternions"]) == [t_len]
    assert ell["step"] == [0]
    # 0xRRGGBBAA
    assert ell["Ellipsoids3D:colors"] == [[0xFF0000FF]]
    # Per-step rows: one ellipse and one mean per step 0..T-1.
    per = ents["/world/belief/per_step/ellipse"]
    assert per["step"] == list(range(t_len))
    assert _n(per["Ellipsoids3D:half_sizes"]) == [1] * t_len
    assert ents["/world/belief/per_step/mean"]["step"] == list(range(t_len))
    np.testing.assert_allclose(
        np.array(per["Ellipsoids3D:centers"])[:, 0, :d], means.numpy(), rtol=1e-6
    )

    assert _n(ents["/world/sigma_points"]["Points3D:positions"]) == [t_len * p_len]
    sp = ents["/world/sigma_points/per_step"]
    assert sp["step"] == list(range(t_len))
    assert _n(sp["Points3D:positions"]) == [p_len] * t_len

    obs = ents["/world/obstacles"]
    assert "step" not in obs, "static data carries no timeline"
    np.testing.assert_allclose(obs["Ellipsoids3D:half_sizes"][0], [[0.5] * 3, [1.0] * 3, [2.0] * 3])
    box = ents["/world/goal/box"]
    np.testing.assert_allclose(box["Boxes3D:centers"][0], [[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(box["Boxes3D:half_sizes"][0], [[1.0, 1.0, 1.0 if d == 3 else 0.0]])
    assert _n(ents["/world/goal/gaussian"]["Ellipsoids3D:half_sizes"]) == [2]  # sigmas (1, 2)
    assert _n(ents["/world/goal/samples"]["Points3D:positions"]) == [10]
    assert _n(ents["/world/plan"]["LineStrips3D:strips"]) == [1]
    assert _n(ents["/world/rollouts"]["LineStrips3D:strips"]) == [4]
    assert _n(ents["/world/push"]["Arrows3D:vectors"]) == [2]
    mesh = ents["/world/robot/link0"]
    assert _n(mesh["Mesh3D:vertex_positions"]) == [8]
    assert _n(mesh["Mesh3D:triangle_indices"]) == [12]
    assert mesh["Transform3D:translation"] == [[[0.0, 0.0, 1.0]]]
    assert ents["/world/robot/link1"]["step"] == [0, 1, 2]
    cost = ents["/world/cost"]
    assert cost["step"] == [0, 1, 2]
    assert cost["Scalars:scalars"] == [[10.0], [9.0], [8.0]]
    if d == 2:  # lifted to the z = 0 plane
        assert all(p[2] == 0.0 for p in ents["/world/goal/samples"]["Points3D:positions"][0])
        assert all(h[2] == 0.0 for h in ell["Ellipsoids3D:half_sizes"][0])


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from xyzw quaternions (textbook formula)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


@pytest.mark.parametrize("d", [2, 3])
def test_logged_ellipsoids_reproduce_the_covariance(tmp_path: Path, d: int) -> None:
    """R diag(h)^2 R^T read back from the file equals sigma^2 * covariance."""
    gen = torch.Generator().manual_seed(10 + d)
    covs = _spd(gen, 20, d)
    covs[0] = torch.diag(torch.tensor([4.0, 1.0, 0.25][:d], dtype=torch.float64))
    covs[1] = torch.zeros(d, d, dtype=torch.float64)  # a known start: degenerate but valid
    sigma = 2.0
    with viz.open_recording(tmp_path / "b.rrd") as rec:
        viz.log_belief(rec, "belief", torch.zeros(20, d), covs, sigma=sigma)
    ell = read_rrd(tmp_path / "b.rrd")["entities"]["/world/belief/ellipses"]
    half = np.array(ell["Ellipsoids3D:half_sizes"][0], dtype=np.float64)
    quat = np.array(ell["Ellipsoids3D:quaternions"][0], dtype=np.float64)
    rot = _quat_to_matrix(quat)
    rebuilt = rot @ (half[:, :, None] ** 2 * np.eye(3)) @ np.swapaxes(rot, -1, -2)
    target = np.zeros((20, 3, 3))
    target[:, :d, :d] = sigma**2 * covs.numpy()
    np.testing.assert_allclose(rebuilt, target, atol=1e-4 * np.abs(target).max())
    np.testing.assert_allclose(np.sort(half[0])[::-1][:d], sigma * np.array([2.0, 1.0, 0.5])[:d])
    np.testing.assert_allclose(half[1], 0.0)


def test_exception_leaves_existing_file_untouched(tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    out.write_bytes(b"previous recording")
    with pytest.raises(RuntimeError, match="boom"), viz.open_recording(out) as rec:
        viz.log_points(rec, "p", np.zeros((3, 2)))
        assert len(list(tmp_path.iterdir())) == 2  # the temp file, next to the target
        raise RuntimeError("boom")
    assert out.read_bytes() == b"previous recording"
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]
    assert not rec.is_open


def test_exception_without_existing_file_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt), viz.open_recording(tmp_path / "run.rrd") as rec:
        viz.log_points(rec, "p", np.zeros((3, 2)))
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_clean_exit_replaces_existing_file(tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    out.write_bytes(b"old")
    with viz.open_recording(out, application_id="unit-test") as rec:
        viz.log_points(rec, "p", np.zeros((3, 3)))
        assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]
    (entry,) = RrdReader(out).recordings()
    assert entry.application_id == "unit-test"
    assert read_rrd(out)["entities"]["/world/p"]["step"] == [0]


def test_recording_is_usable_only_while_open(tmp_path: Path) -> None:
    recording = viz.open_recording(tmp_path / "r.rrd")
    with pytest.raises(RuntimeError, match="not open"):
        viz.log_scalar(recording, "x", 1.0)
    with recording as rec:
        viz.log_scalar(rec, "x", 1.0)
    with pytest.raises(RuntimeError, match="closed"):
        viz.log_scalar(rec, "x", 1.0)
    with pytest.raises(RuntimeError, match="once"), recording:
        pass


def test_raw_recording_stream_is_accepted(tmp_path: Path) -> None:
    stream = rr.RecordingStream("raw")
    stream.save(tmp_path / "raw.rrd")
    viz.set_step(stream, 4)
    viz.log_gaussian(stream, "g", [0.0, 0.0, 0.0], np.eye(3), sigmas=(1, 2, 3))
    stream.disconnect()
    g = read_rrd(tmp_path / "raw.rrd")["entities"]["/world/g"]
    assert g["step"] == [4]
    assert _n(g["Ellipsoids3D:half_sizes"]) == [3]


def test_rerun_disabled_by_env_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RuntimeError, match="disabled"), viz.open_recording(tmp_path / "r.rrd"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_entity_path_convention() -> None:
    assert viz.entity_path("belief") == "world/belief"
    assert viz.entity_path("/goal/box/") == "world/goal/box"
    assert viz.entity_path("world/robot/link0") == "world/robot/link0"
    for bad in ("", "/", "a//b"):
        with pytest.raises(ValueError, match="path"):
            viz.entity_path(bad)


T, D = 4, 2
GOOD_MEANS, GOOD_COVS = torch.zeros(T, D), torch.eye(D).expand(T, D, D)
BAD_CALLS: dict[str, tuple[Any, ...]] = {
    "means 4-d": (viz.log_belief, ("b", torch.zeros(T, 4), torch.eye(4).expand(T, 4, 4))),
    "means 1-d": (viz.log_belief, ("b", torch.zeros(T), GOOD_COVS)),
    "covariances T": (viz.log_belief, ("b", GOOD_MEANS, GOOD_COVS[:3])),
    "covariances not psd": (viz.log_belief, ("b", GOOD_MEANS, -GOOD_COVS)),
    "covariances asym": (
        viz.log_belief,
        ("b", GOOD_MEANS, torch.tensor([[1.0, 0.5], [0, 1]]).expand(T, 2, 2)),
    ),
    "means nan": (viz.log_belief, ("b", torch.full((T, D), math.nan), GOOD_COVS)),
    "sigma": (viz.log_belief, ("b", GOOD_MEANS, GOOD_COVS), {"sigma": 0.0}),
    "color shape": (viz.log_belief, ("b", GOOD_MEANS, GOOD_COVS), {"color": (1, 2)}),
    "color range": (viz.log_belief, ("b", GOOD_MEANS, GOOD_COVS), {"color": (2.0, 0.0, 0.0)}),
    "sigma points 2-d": (viz.log_sigma_points, ("s", torch.zeros(T, D))),
    "path 1-d": (viz.log_path, ("p", torch.zeros(T))),
    "points 5-d": (viz.log_points, ("p", torch.zeros(3, 5))),
    "points colors": (viz.log_points, ("p", torch.zeros(3, 2)), {"colors": np.zeros((2, 3))}),
    "points radii": (viz.log_points, ("p", torch.zeros(3, 2)), {"radii": [1.0, 2.0]}),
    "points strings": (viz.log_points, ("p", [["a", "b"]])),
    "sphere radii count": (viz.log_spheres, ("o", torch.zeros(3, 2), [1.0, 2.0])),
    "sphere radii negative": (viz.log_spheres, ("o", torch.zeros(2, 2), [1.0, -2.0])),
    "box low > high": (viz.log_box, ("g", [1.0, 1.0], [0.0, 2.0])),
    "box shapes": (viz.log_box, ("g", [0.0, 0.0], [1.0, 1.0, 1.0])),
    "gaussian cov": (viz.log_gaussian, ("g", [0.0, 0.0], np.eye(3))),
    "gaussian sigmas": (viz.log_gaussian, ("g", [0.0, 0.0], np.eye(2), ())),
    "arrows": (viz.log_arrows, ("a", torch.zeros(2, 3), torch.zeros(3, 3))),
    "mesh vertices 2-d": (viz.log_mesh, ("m", np.zeros((3, 2)), [[0, 1, 2]])),
    "mesh face index": (viz.log_mesh, ("m", np.zeros((3, 3)), [[0, 1, 3]])),
    "mesh quaternion": (
        viz.log_mesh,
        ("m", np.zeros((3, 3)), [[0, 1, 2]], ([0.0, 0, 0], [0.0, 0, 0, 2])),
    ),
    "transform translation": (viz.log_transform, ("l", [0.0, 0.0], [0.0, 0, 0, 1])),
    "scalar vector": (viz.log_scalar, ("c", [1.0, 2.0])),
    "scalar inf": (viz.log_scalar, ("c", math.inf)),
    "empty path": (viz.log_scalar, ("", 1.0)),
}


@pytest.mark.parametrize("case", BAD_CALLS)
def test_bad_input_raises_value_error(tmp_path: Path, case: str) -> None:
    fn, args, *rest = BAD_CALLS[case]
    kwargs = rest[0] if rest else {}
    with viz.open_recording(tmp_path / "r.rrd") as rec:
        with pytest.raises(ValueError):
            fn(rec, *args, **kwargs)
    # The bad call logged nothing.
    assert {e for e in read_rrd(tmp_path / "r.rrd")["entities"] if e.startswith("/world")} == set()


def test_bad_recording_argument(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="rec must be"):
        viz.log_scalar("not a recording", "x", 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="application_id"):
        viz.open_recording(tmp_path / "r.rrd", application_id="")
    with pytest.raises(ValueError, match="directory"):
        viz.open_recording(tmp_path)
    with viz.open_recording(tmp_path / "r.rrd") as rec, pytest.raises(ValueError, match="step"):
        rec.set_step(1.5)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "args",
    [
        ["plan", "dubins", "--goal", "uniform", "--reduced"],
        ["plan", "ball", "--reduced", "--no-progress"],
        ["solve", "--reduced", "--execute", "2", "--no-progress"],
    ],
    ids=["dubins", "ball", "solve"],
)
def test_figures_have_units_legends_and_panel_titles(args, tmp_path, monkeypatch):
    """Every panel of the three figures: axis labels in metres, a title; a legend per figure."""
    from matplotlib.figure import Figure
    from typer.testing import CliRunner

    import skillplan.cli.plan_ball
    import skillplan.cli.plan_dubins
    import skillplan.cli.solve  # noqa: F401
    from skillplan.cli import app, plan_app

    if not any(g.typer_instance is plan_app for g in app.registered_groups):
        app.add_typer(plan_app, name="plan")
    saved: list[Figure] = []
    save = Figure.savefig
    monkeypatch.setattr(
        Figure, "savefig", lambda fig, *a, **k: (saved.append(fig), save(fig, *a, **k))
    )
    png = tmp_path / "figure.png"
    result = CliRunner().invoke(app, [*args, "--figure", str(png)])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = saved
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends and all(len(legend.get_texts()) >= 3 for legend in legends)
    for ax in fig.axes:
        assert ax.get_xlabel().endswith("(m)") and ax.get_ylabel().endswith("(m)")
        assert ax.get_title()

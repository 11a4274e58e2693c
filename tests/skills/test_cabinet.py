"""Cabinet scenes: the shipped TOML files, board and compartment geometry, bad input.

Independent references: board and compartment bounds written out by hand from the
scene's numbers, SciPy rotations for hull vertices and the centre of mass.
"""

from __future__ import annotations

import copy
import itertools
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from skillplan._paths import SCENES_DIR
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes import cabinet
from skillplan.skills.scenes.cabinet import CabinetScene, list_scenes, load_scene

SHIPPED = ("cabinet-tall", "cabinet-dense", "cabinet-offset", "cabinet-wide")


def _documented() -> str:
    """The TOML example of the module docstring (opening 0.78, depth 0.36, shelf 0.33)."""
    doc = cabinet.__doc__ or ""
    block = doc[doc.index('    name = "cabinet-tall"') : doc.index("Positions of the object")]
    return "\n".join(line[4:] for line in block.rstrip().splitlines()) + "\n"


# The hand-computed bounds below use the documented example, not the shipped scenes
# (whose numbers are tuned).
BASE = tomllib.loads(_documented())


@pytest.fixture(scope="module")
def geometry() -> ObjectGeometry:
    return ObjectGeometry.load()


def world_hull(geometry: ObjectGeometry, pose: np.ndarray) -> np.ndarray:
    """Hull vertices ``[V, 3]`` at ``pose`` by SciPy (not the module's quaternion code)."""
    return Rotation.from_quat(pose[3:]).apply(geometry.hull_vertices) + pose[:3]


def dump(data: dict[str, Any]) -> str:
    """A minimal TOML writer for the scene's flat tables."""

    def value(v: Any) -> str:
        return json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for table, section in data.items():
        if isinstance(section, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {value(v)}" for k, v in section.items()]
    return "\n".join(lines) + "\n"


def write_scene(tmp_path: Path, edit) -> Path:
    data = copy.deepcopy(BASE)
    edit(data)
    path = tmp_path / "scene.toml"
    path.write_text(dump(data))
    return path


def test_shipped_scenes_load(geometry):
    assert set(SHIPPED) <= set(list_scenes())
    for name in SHIPPED:
        scene = load_scene(name)
        assert scene.name == name and scene.source == SCENES_DIR / f"{name}.toml"
        assert len(scene.boards()) == 4 + len(scene.shelves)
        # the same file by path gives the same scene
        again = load_scene(SCENES_DIR / f"{name}.toml")
        assert again.shelves == scene.shelves and again.opening_x == scene.opening_x
    tall, dense = load_scene("cabinet-tall"), load_scene("cabinet-dense")
    upright = geometry.poses[0]
    top = float(
        world_hull(geometry, np.r_[0.0, 0.0, upright.height, upright.quaternion])[:, 2].max()
    )
    assert 2 * tall.compartment().half_extents[2] > top  # the upright bottle fits under the shelf
    assert 2 * dense.compartment().half_extents[2] < top  # ... and does not in the dense one
    for held_out in ("cabinet-offset", "cabinet-wide"):
        other = load_scene(held_out)
        assert other.center_y != tall.center_y and other.opening_x != tall.opening_x
        assert other.shelves != tall.shelves and other.shelves != dense.shelves


def test_board_and_compartment_bounds_by_hand(tmp_path):
    s = load_scene(
        write_scene(tmp_path, lambda d: None)
    )  # opening 0.78, y +/-0.25, depth 0.36, height 0.62, board 0.02
    bounds = {b.name: (b.lower, b.upper) for b in s.boards()}
    expected = {
        "wall_left": ([0.78, -0.27, 0.0], [1.16, -0.25, 0.62]),
        "wall_right": ([0.78, 0.25, 0.0], [1.16, 0.27, 0.62]),
        "back": ([1.14, -0.25, 0.0], [1.16, 0.25, 0.62]),
        "top": ([0.78, -0.27, 0.62], [1.16, 0.27, 0.64]),
        "shelf0": ([0.78, -0.25, 0.33], [1.14, 0.25, 0.35]),
    }
    assert bounds.keys() == expected.keys()
    for name, (lo, hi) in expected.items():
        np.testing.assert_allclose(bounds[name][0], lo, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(bounds[name][1], hi, atol=1e-12, err_msg=name)
    c0, c1 = s.compartment(0), s.compartment(1)
    np.testing.assert_allclose(c0.lower, [0.78, -0.25, 0.0], atol=1e-12)
    np.testing.assert_allclose(c0.upper, [1.14, 0.25, 0.33], atol=1e-12)
    np.testing.assert_allclose(c1.lower, [0.78, -0.25, 0.35], atol=1e-12)
    np.testing.assert_allclose(c1.upper, [1.14, 0.25, 0.62], atol=1e-12)
    assert s.compartment().name == "compartment0"
    with pytest.raises(ValueError, match="out of range"):
        s.compartment(2)


@pytest.mark.parametrize("name", SHIPPED)
def test_boards_touch_but_never_overlap(name):
    s = load_scene(name)
    boxes = s.boards()
    for a, b in itertools.combinations(boxes, 2):
        overlap = np.minimum(a.upper, b.upper) - np.maximum(a.lower, b.lower)
        assert overlap.min() <= 1e-12, (a.name, b.name)
    for i in range(len(s.shelves) + 1):
        room = s.compartment(i)
        for b in boxes:
            overlap = np.minimum(room.upper, b.upper) - np.maximum(room.lower, b.lower)
            assert overlap.min() <= 1e-12, (room.name, b.name)
    # the boards' total volume is the mesh's
    volume = sum(float(np.prod(2 * b.half_extents)) for b in boxes)
    assert s.meshes().volume == pytest.approx(volume, rel=1e-9)


@pytest.mark.parametrize("name", SHIPPED)
def test_initial_pose_puts_the_com_above_position(name, geometry):
    s = load_scene(name)
    pose = s.initial_pose(geometry)
    com = Rotation.from_quat(pose[3:]).apply(geometry.center_mass) + pose[:3]
    np.testing.assert_allclose(com[:2], s.object_position, atol=1e-12)
    hull = world_hull(geometry, pose)
    assert hull[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # resting on the counter
    assert hull[:, 0].max() < s.opening_x  # in front of the cabinet


def test_initial_pose_yaw_and_resting(geometry, tmp_path):
    def edit(d):
        d["object"].update(resting="front", yaw_deg=30.0)

    s = load_scene(write_scene(tmp_path, edit))
    pose = s.initial_pose(geometry)
    rest = geometry.poses[1]
    expected = Rotation.from_euler("z", 30, degrees=True) * Rotation.from_quat(rest.quaternion)
    assert (Rotation.from_quat(pose[3:]) * expected.inv()).magnitude() < 1e-9
    assert pose[2] == pytest.approx(rest.height)


def test_contains_matches_vertex_bounds(geometry, tmp_path):
    s = load_scene(write_scene(tmp_path, lambda d: None))
    rng = np.random.default_rng(3)
    lo, hi = np.array([0.78, -0.25, 0.0]), np.array([1.14, 0.25, 0.33])
    n = 400
    yaw = rng.uniform(-np.pi, np.pi, n)
    rest = [geometry.poses[k] for k in rng.integers(3, size=n)]
    quats = [
        (Rotation.from_euler("z", y) * Rotation.from_quat(r.quaternion)).as_quat()
        for y, r in zip(yaw, rest, strict=True)
    ]
    xy = rng.uniform([0.6, -0.4], [1.3, 0.4], (n, 2))
    z = np.array([r.height for r in rest]) + rng.choice([0.0, 0.09], n)
    poses = np.column_stack([xy, z, quats])
    inside = s.contains(poses, geometry)
    hulls = [world_hull(geometry, p) for p in poses]
    expected = np.array([bool(np.all((h >= lo - 1e-9) & (h <= hi + 1e-9))) for h in hulls])
    np.testing.assert_array_equal(inside, expected)
    assert 20 < inside.sum() < n - 20  # both outcomes exercised


def _set(table: str, key: str, value: Any):
    def edit(d):
        (d if table == "" else d[table])[key] = value

    return edit


def _drop(table: str, key: str):
    def edit(d):
        del (d if table == "" else d[table])[key]

    return edit


BAD = [
    (_set("cabinet", "depht", 0.3), r"unknown \[cabinet\] keys \['depht'\]"),
    (_set("", "lights", "on"), r"unknown keys \['lights'\]"),
    (_set("", "drawer", {"a": 1}), "unknown keys"),
    (_drop("goal", "seed"), r"missing \[goal\] keys \['seed'\]"),
    (_drop("", "cabinet"), r"missing table \[cabinet\]"),
    (_set("cabinet", "width", "wide"), r"\[cabinet\] width must be a number"),
    (_set("goal", "samples", 10.5), r"\[goal\] samples must be an integer"),
    (_set("cabinet", "shelves", ["a"]), r"\[cabinet\] shelves must be a list of numbers"),
    (
        _set("object", "resting", "sideways"),
        "has no resting pose 'sideways'; it has \\['upright', 'front', 'back'\\]",
    ),
    (_set("object", "position", [0.6]), "must hold 2 numbers"),
    (_set("cabinet", "depth", 0.0), "depth must be positive"),
    (_set("cabinet", "board", -0.01), "board must be positive"),
    (_set("goal", "samples", 0), "samples and min_samples must be positive"),
    (_set("goal", "position_std", [0.1, -0.1]), "position_std must be 2 positive"),
    (_set("goal", "tilt_std_deg", 0.0), "goal tilt_std_deg must be positive"),
    (_set("cabinet", "shelves", [0.2, 0.21]), r"shelves at 0.2 and 0.21 m overlap"),
    (_set("cabinet", "shelves", [0.3, 0.2]), "increasing order"),
    (_set("cabinet", "shelves", [0.7]), "floating shelf at 0.7 m: at or above the top"),
    (_set("cabinet", "shelves", [-0.1]), "floating shelf at -0.1 m: at or below the counter"),
    (_set("cabinet", "shelves", [0.61]), "overlaps the top board"),
    (_set("goal", "compartment", 2), "goal compartment 2 is out of range"),
    (_set("goal", "compartment", -1), "goal compartment -1 is out of range"),
    (_set("cabinet", "shelves", [0.04]), "fits goal compartment 0 .* in no resting pose"),
    (_set("cabinet", "width", 0.045), "fits goal compartment 0 .* in no resting pose"),
    (_set("object", "down", [0.0, 1.0]), r"\[object\] down must hold 3 numbers"),
    (_set("object", "down", [0.0, 0.0, -1.0]), "needs one of resting .* or down"),
    (_set("object", "mesh", "mug"), "unknown object 'mug'; shipped objects: bottle"),
    (_set("object", "mesh", "mug.obj"), "object file .*mug.obj does not exist"),
    (_set("cabinet", "opening_x", 0.68), "overlaps the object's initial pose"),
]


@pytest.mark.parametrize(("edit", "message"), BAD)
def test_bad_scene_is_named(tmp_path, edit, message):
    path = write_scene(tmp_path, edit)
    with pytest.raises(ValueError, match=message) as err:
        load_scene(path)
    text = str(err.value)
    assert str(path) in text and "\n" not in text


def test_base_scene_round_trips(tmp_path):
    s = load_scene(write_scene(tmp_path, lambda d: None))
    assert isinstance(s, CabinetScene) and s.shelves == (0.33,)


def test_unknown_scene_and_bad_files(tmp_path):
    with pytest.raises(ValueError, match=r"unknown scene 'kitchen'; shipped: .*cabinet-tall"):
        load_scene("kitchen")
    with pytest.raises(ValueError, match=r"does not exist$"):
        load_scene(tmp_path / "missing.toml")
    (tmp_path / "x.toml").mkdir()
    with pytest.raises(ValueError, match=r"x\.toml is a directory"):
        load_scene(tmp_path / "x.toml")


def test_a_shipped_scene_path_from_elsewhere_gets_a_hint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"did you mean --scene cabinet-tall\?"):
        load_scene("data/scenes/cabinet-tall.toml")
    assert load_scene("cabinet-tall").name == load_scene(SCENES_DIR / "cabinet-tall.toml").name


def test_bad_scene_files(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\n[cabinet\n')
    with pytest.raises(ValueError, match=r"broken.toml: not valid TOML") as err:
        load_scene(bad)
    assert "\n" not in str(err.value)


def test_documented_format_is_a_valid_scene(tmp_path):
    """The TOML example in the module docstring loads (the format's documentation stays true)."""
    path = tmp_path / "documented.toml"
    path.write_text(_documented())
    scene = load_scene(path)
    assert scene.goal_min_samples == 50 and scene.goal_height_std == 0.001
    assert scene.goal_tilt_std == pytest.approx(np.deg2rad(1.0))

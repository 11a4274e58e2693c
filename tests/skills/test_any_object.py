"""Any object: object files, trimesh's stable poses, and the pipeline on a mesh the test writes.

The geometry is checked against closed forms for a box (resting heights are its
half-extents, mass is density x volume, inertia m (b^2 + c^2) / 12); the pipeline
(``collect --object``, ``train``, ``solve --scene`` with ``mesh =``) runs end to end
on a carton the test makes with trimesh, at reduced size.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from skillplan._paths import SCENES_DIR
from skillplan.skills.objects.files import load_mesh, load_object, mesh_identity, write_exact_obj
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.plan.solve import DEFAULT_MODEL, shipped_model
from skillplan.skills.scenes.cabinet import load_scene

EXTENTS = (0.06, 0.09, 0.15)  # a carton (m)


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def write_carton(directory: Path, mass: float | None = 0.3, scale: float = 1.0) -> Path:
    """An object TOML and its mesh (a box, coordinates divided by ``scale``)."""
    box = trimesh.creation.box(EXTENTS)
    write_exact_obj(trimesh.Trimesh(box.vertices / scale, box.faces), directory / "carton.obj", "")
    lines = ['mesh = "carton.obj"', f"scale = {scale!r}"] + ([f"mass = {mass!r}"] if mass else [])
    (directory / "carton.toml").write_text("\n".join(lines) + "\n")
    return directory / "carton.toml"


def test_a_box_rests_on_its_faces_by_probability(tmp_path):
    g = ObjectGeometry.load(write_carton(tmp_path, mass=None))
    half = np.array(EXTENTS) / 2
    # six faces, each resting with the origin (the centre) at that face's half-extent
    assert len(g.poses) == 6
    heights = sorted(p.height for p in g.poses)
    np.testing.assert_allclose(heights, np.repeat(np.sort(half), 2), atol=1e-12)
    probabilities = [p.probability for p in g.poses]
    assert probabilities == sorted(probabilities, reverse=True) and sum(probabilities) <= 1 + 1e-9
    assert g.poses[0].height == pytest.approx(half.min())  # the broadest face is likeliest
    assert [p.name for p in g.poses] == [f"pose{i}" for i in range(6)]
    # mass from the default density, inertia of a solid box about its centre
    a, b, c = EXTENTS
    m = 1000.0 * a * b * c
    assert g.mass == pytest.approx(m, rel=1e-12)
    expected = m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(g.inertia, expected, rtol=1e-9)
    # a scene's down direction picks the nearest pose
    assert g.poses[g.nearest_pose([0.1, 0.0, -1.0])].normal @ [0.0, 0.0, -1.0] > 0.99


def test_a_mesh_in_millimetres_scaled_in_its_toml_is_the_same_object(tmp_path):
    metres = ObjectGeometry.load(write_carton(tmp_path, scale=1.0))
    mm = tmp_path / "mm"
    mm.mkdir()
    millimetres = ObjectGeometry.load(write_carton(mm, scale=0.001))
    np.testing.assert_allclose(millimetres.hull_vertices, metres.hull_vertices, atol=1e-12)
    assert [p.height for p in millimetres.poses] == pytest.approx([p.height for p in metres.poses])


def bad_object(tmp_path: Path, case: str) -> Path:
    box = trimesh.creation.box(EXTENTS)
    path = tmp_path / "bad.obj"
    if case == "empty":
        path.write_text("")
    elif case == "garbage":
        path.write_bytes(b"\x00\xff" * 100)
    elif case == "millimetres":
        write_exact_obj(trimesh.Trimesh(box.vertices * 1000, box.faces), path, "")
    elif case == "tiny":
        write_exact_obj(trimesh.Trimesh(box.vertices * 0.01, box.faces), path, "")
    elif case == "com outside":
        write_exact_obj(box, path, "")
        path = tmp_path / "bad.toml"
        path.write_text('mesh = "bad.obj"\ncom = [0.5, 0.0, 0.0]\n')
    elif case == "unknown key":
        write_exact_obj(box, path, "")
        path = tmp_path / "bad.toml"
        path.write_text('mesh = "bad.obj"\ncolour = "red"\n')
    elif case == "no such pose":
        write_exact_obj(box, path, "")
        path = tmp_path / "bad.toml"
        path.write_text('mesh = "bad.obj"\n[poses]\ntilted = [1.0, 1.0, -1.0]\n')
    elif case == "negative mass":
        write_exact_obj(box, path, "")
        path = tmp_path / "bad.toml"
        path.write_text('mesh = "bad.obj"\nmass = -1.0\n')
    elif case == "wrong suffix":
        path = tmp_path / "bad.dae"
        path.write_text("<xml/>")
    return path


BAD = {
    "empty": "cannot be read|holds no triangles",
    "garbage": "cannot be read|holds no triangles",
    "millimetres": "suggests millimetres",
    "tiny": "smaller than the pusher",
    "com outside": "lies outside the object's hull",
    "unknown key": r"unknown keys \['colour'\]",
    "no such pose": "no stable pose has its down direction",
    "negative mass": "mass must",
    "wrong suffix": "give a mesh",
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_object_files_are_one_line_errors(tmp_path, case):
    path = bad_object(tmp_path, case)
    with pytest.raises(ValueError, match=BAD[case]) as err:
        ObjectGeometry.load(path)
    assert "\n" not in str(err.value) and path.name in str(err.value)


def test_bad_object_on_the_command_line_exits_2_with_one_line(tmp_path):
    for case in ("millimetres", "unknown key", "garbage"):
        path = bad_object(tmp_path, case)
        result = cli(
            "collect", "--out", str(tmp_path / "d"), "--pushes", "2", "--object", str(path)
        )
        assert result.returncode == 2, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
        assert not (tmp_path / "d").exists()


def test_a_mesh_with_a_hole_is_replaced_by_its_hull_with_a_warning(tmp_path):
    box = trimesh.creation.box(EXTENTS)
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1])  # one triangle missing
    write_exact_obj(open_box, tmp_path / "open.obj", "")
    with pytest.warns(UserWarning, match="not watertight: its convex hull is used"):
        g = ObjectGeometry.load(load_object(tmp_path / "open.obj"))
    assert g.mesh.is_watertight and g.mass == pytest.approx(1000.0 * np.prod(EXTENTS))


def test_the_bottle_is_an_object_file_with_named_poses():
    spec = load_object("bottle")
    assert spec.mesh.name == "bottle.obj" and spec.mass == 0.5
    assert [name for name, _ in spec.poses] == ["upright", "front", "back"]


def scene_for(tmp_path: Path, obj_line: str, pose_line: str) -> Path:
    """cabinet-tall with another ``[object]`` mesh and starting pose."""
    text = (SCENES_DIR / "cabinet-tall.toml").read_text()
    text = text.replace('resting = "upright"', f"{obj_line}\n{pose_line}")
    path = tmp_path / "carton-scene.toml"
    path.write_text(text)
    return path


def test_collect_train_and_solve_on_a_users_own_mesh(tmp_path):
    obj = write_carton(tmp_path)
    data, model = tmp_path / "push-carton", tmp_path / "carton.safetensors"
    collect = cli(
        *("collect", "--out", str(data), "--pushes", "24", "--shard-size", "6"),
        *("--noops", "1", "--object", str(obj), "--workers", "1", "--no-progress"),
        *("--json", "-"),
    )
    assert collect.returncode == 0, collect.stderr
    manifest = json.loads((data / "manifest.json").read_text())
    identity = mesh_identity(load_mesh(tmp_path / "carton.obj"))
    assert manifest["scene"]["object"]["mesh_sha256"] == identity
    assert manifest["scene"]["object"]["mass"] == 0.3 and "bottle" not in manifest["scene"]
    # the dataset keeps its object: the copy is the same object, bit for bit
    copy = ObjectGeometry.load(data / "object.toml")
    assert copy.identity() == ObjectGeometry.load(obj).identity()
    report = json.loads(collect.stdout)
    assert report["outcomes"]["initial"] == [f"pose{i}" for i in range(6)]

    train = cli(
        *("train", "--data", str(data), "--config", "tiny", "--out", str(model)),
        "--no-progress",
    )
    assert train.returncode == 0, train.stderr
    card = json.loads(model.with_suffix(".json").read_text())
    assert card["object"]["mesh_sha256"] == identity and card["object"]["mass"] == 0.3
    assert f"--object {data / 'object.toml'}" in card["commands"]["collect"]

    scene = scene_for(tmp_path, 'mesh = "carton.toml"', "down = [0.0, 0.0, -1.0]")
    cabinet = load_scene(scene)
    assert cabinet.object.name == "carton"
    out = tmp_path / "solve.json"
    solve = cli(
        *("solve", "--scene", str(scene), "--model", str(model), "--reduced"),
        *("--max-steps", "1", "--execute", "2", "--no-progress", "--json", str(out)),
    )
    assert solve.returncode == 0, solve.stderr
    result = json.loads(out.read_text())
    assert result["num_steps"] == 1 and 0.0 <= result["executed_success_rate"] <= 1.0
    assert isinstance(result["accepted"], bool)
    # the shipped bottle model refuses the carton scene, and the carton model a bottle scene;
    # with no --model, no shipped model is for this carton
    bottle_model = str(DEFAULT_MODEL)
    wrong = cli("solve", "--scene", str(scene), "--model", bottle_model, "--no-progress")
    assert wrong.returncode == 2 and "is for another object" in wrong.stderr
    wrong = cli("solve", "--scene", str(scene), "--reduced", "--no-progress")
    assert wrong.returncode == 2 and "no shipped model is for object carton" in wrong.stderr
    wrong = cli("solve", "--scene", "cabinet-tall", "--model", str(model), "--no-progress")
    assert wrong.returncode == 2 and "is for another object" in wrong.stderr


def test_solve_finds_the_shipped_model_for_the_scenes_object(tmp_path):
    assert shipped_model(ObjectGeometry.load("bottle")) == DEFAULT_MODEL
    with pytest.raises(ValueError, match="no shipped model is for object carton"):
        shipped_model(ObjectGeometry.load(write_carton(tmp_path)))


def test_the_shipped_carton_model_matches_its_card():
    """The second shipped object: its model is for its mesh, and the card's App. E.3
    topple-frequency comparison (fresh middle pushes) holds."""
    from skillplan.skills.model.checkpoint import card_path, load_model, read_card

    geometry = ObjectGeometry.load("carton")
    path = shipped_model(geometry)
    model, card = load_model(path, kind="mdn"), read_card(path)
    assert card_path(path).name == "push-carton-mdn3.json"
    assert card["object"]["mesh_sha256"] == geometry.digest and card["object"]["mass"] == 0.35
    assert card["commands"]["collect"].endswith("--focus 0.3333 --object carton")
    assert model.spec.components == 3 and model.mirror  # the box is mirror symmetric in y
    fresh = card["middle_fresh"]
    assert fresh["pushes"] >= 100 and abs(fresh["topple_gap"]) <= 3 * fresh["topple_gap_se"] + 0.05
    assert [p.name for p in geometry.poses] == [
        "upright",
        "front",
        "back",
        "left",
        "right",
        "inverted",
    ]

"""Object meshes as data: exact round trips, the shipped identity, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from skillplan._paths import MODELS_DIR, OBJECTS_DIR
from skillplan.skills.objects.files import load_mesh, mesh_identity, shipped_object, write_exact_obj


def test_exact_obj_reads_back_bit_identically(tmp_path: Path):
    rng = np.random.default_rng(0)
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.0731)
    mesh.vertices = mesh.vertices + rng.normal(scale=1e-3, size=mesh.vertices.shape)
    path = write_exact_obj(mesh, tmp_path / "ball.obj", "a test\nobject")
    back = load_mesh(path)
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert mesh_identity(back) == mesh_identity(mesh)
    # the identity is the numbers, not the formatting: other comments and spacing
    reformatted = tmp_path / "spaced.obj"
    text = path.read_text().replace("# a test", "# another header").replace(" ", "   ")
    reformatted.write_text(text)
    assert mesh_identity(load_mesh(reformatted)) == mesh_identity(mesh)


def test_shipped_model_card_names_the_shipped_mesh_without_manifold3d():
    """The card's object identity is the shipped file's, loaded with manifold3d unimportable."""
    code = f"""
import json, sys
sys.modules["manifold3d"] = None  # any import of it now raises ImportError
from skillplan.skills.objects.geometry import ObjectGeometry
g = ObjectGeometry.load()
card = json.loads(open({str(MODELS_DIR / "push-mdn3.json")!r}).read())
print(json.dumps({{"card": card["object"]["mesh_sha256"], "mesh": g.digest,
                  "generator": "skillplan.skills.objects.bottle_mesh" in sys.modules}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout)
    assert result["card"] == result["mesh"]
    assert not result["generator"]
    # and the hash is of the file's numbers: recomputed here from a plain parse of it
    lines = (OBJECTS_DIR / "bottle.obj").read_text().splitlines()
    verts = np.array([[float(t) for t in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    faces = np.array([[int(t) - 1 for t in ln.split()[1:]] for ln in lines if ln.startswith("f ")])
    assert mesh_identity(trimesh.Trimesh(verts, faces, process=False)) == result["card"]


def test_bad_mesh_files_raise_one_line(tmp_path: Path):
    with pytest.raises(ValueError, match="does not exist"):
        load_mesh(tmp_path / "nope.obj")
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(ValueError, match=r"empty\.obj"):
        load_mesh(tmp_path / "empty.obj")
    (tmp_path / "junk.stl").write_bytes(b"\x00\x01garbage" * 7)
    with pytest.raises(ValueError, match=r"junk\.stl"):
        load_mesh(tmp_path / "junk.stl")
    open_box = trimesh.creation.box((0.1, 0.1, 0.1))
    open_box.faces = open_box.faces[:-1]
    write_exact_obj(open_box, tmp_path / "open.obj", "one face missing")
    with pytest.raises(ValueError, match="not watertight"):
        load_mesh(tmp_path / "open.obj")
    with pytest.raises(ValueError, match="shipped objects: bottle"):
        shipped_object("teapot")

"""Furniture from meshes and URDFs: box decomposition, FCL goals, PyBullet, bad files.

Independent references: linear-programming feasibility for the triangle-box test,
the generalised winding number (closed form) for "inside the mesh", FCL spheres
for "a distance away from the mesh", the shipped bookcase's raked back as the
plane ``x + 0.1 z = 1.14`` (closed form), the shelf's top face for a body at rest
in PyBullet, and PyBullet's own link bounds for a URDF read back.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from skillplan._paths import FURNITURE_DIR, SCENES_DIR
from skillplan.skills.objects.files import write_exact_obj
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.scenes.cabinet import load_scene
from skillplan.skills.scenes.furniture import Placement, load_furniture
from skillplan.skills.scenes.furniture_scene import FurnitureScene
from skillplan.skills.scenes.goals import BoardCollisionChecker
from skillplan.skills.scenes.urdf import urdf_parts
from skillplan.skills.scenes.voxel_boxes import box_decomposition, triangle_box_overlap
from skillplan.skills.sim.bullet import pb
from skillplan.skills.sim.scene import PushScene, SceneConfig
from tests.tasks.check import check_cli_errors
from tests.test_viz import read_rrd

BACK_PLANE = 1.14  # the shipped scene's bookcase: its back's inner face is x + 0.1 z = 1.14


@pytest.fixture(scope="module")
def geometry() -> ObjectGeometry:
    return ObjectGeometry.load()


@pytest.fixture(scope="module")
def bookcase() -> FurnitureScene:
    scene = load_scene("bookcase-slide")
    assert isinstance(scene, FurnitureScene)
    return scene


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number ``[N]`` of points ``[N, 3]`` (1 inside a closed mesh, 0
    outside): the solid angles of the triangles (Van Oosterom and Strackee) over 4 pi."""
    out = []
    for chunk in np.array_split(points, max(1, len(points) // 500)):
        t = mesh.triangles[None] - chunk[:, None, None, :]  # [n, F, 3, 3]
        a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        dot = lambda x, y: np.einsum("nfi,nfi->nf", x, y)  # noqa: E731
        den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
        out.append(2 * np.arctan2(det, den).sum(-1) / (4 * np.pi))
    return np.concatenate(out)


def inside_boxes(boxes, points: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for box in boxes:
        inside |= box.contains(points)
    return inside


def near_mesh(mesh: trimesh.Trimesh, points: np.ndarray, radius: float) -> np.ndarray:
    """Whether a sphere of ``radius`` about each point touches the mesh's triangles (FCL)."""
    manager = trimesh.collision.CollisionManager()
    manager.add_object("mesh", mesh)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return np.array(
        [
            manager.in_collision_single(
                ball, transform=trimesh.transformations.translation_matrix(p)
            )
            for p in points
        ]
    )


# -- the box decomposition ---------------------------------------------------------------


def test_triangle_box_overlap_agrees_with_linear_programming():
    """Some convex combination of the vertices lies in the cube iff an LP is feasible."""
    rng = np.random.default_rng(0)
    n = 600
    tri = rng.normal(size=(n, 1, 3)) * 0.7 + rng.normal(size=(n, 3, 3)) * 0.5
    got = triangle_box_overlap(tri, np.zeros((n, 3)), 0.5)
    ref = np.empty(n, dtype=bool)
    for i, t in enumerate(tri):
        a = np.vstack([t.T, -t.T])
        res = linprog(np.zeros(3), a, np.full(6, 0.5), np.ones((1, 3)), [1.0], [(0, None)] * 3)
        ref[i] = res.status == 0
    np.testing.assert_array_equal(got, ref)
    assert 0.3 < ref.mean() < 0.7  # both outcomes exercised


def test_decomposition_of_a_grid_aligned_box_is_the_box_half_a_pitch_proud():
    """A box whose sides are whole pitches comes back as one box, each face p / 2 out."""
    pitch = 0.01
    box = trimesh.creation.box(extents=[0.2, 0.05, 0.13])
    box.apply_translation([0.31, -0.2, 0.065])
    boxes = box_decomposition(box, pitch)
    assert len(boxes) == 1
    np.testing.assert_allclose(boxes[0].lower, box.bounds[0] - pitch / 2, atol=1e-12)
    np.testing.assert_allclose(boxes[0].upper, box.bounds[1] + pitch / 2, atol=1e-12)


def test_decomposition_covers_the_bookcase_and_stays_near_it(bookcase):
    """Every point inside the mesh (winding number) is in a box; no point farther than a
    voxel diagonal from the mesh (FCL sphere) and outside it is; the measured numbers."""
    mesh, pitch, boxes = bookcase.furniture.mesh, bookcase.furniture.pitch, bookcase.boxes()
    assert mesh.is_watertight and len(boxes) < 100
    rng = np.random.default_rng(1)
    pts = rng.uniform(mesh.bounds[0] - 0.02, mesh.bounds[1] + 0.02, (6000, 3))
    w = winding_number(mesh, pts)
    assert np.all((np.abs(w) < 1e-6) | (np.abs(w - 1) < 1e-6))
    inside, boxed = w > 0.5, inside_boxes(boxes, pts)
    assert inside.sum() > 300 and boxed[inside].all()  # covers the solid
    outside = pts[~inside & boxed]  # box points outside the mesh: all within a diagonal
    assert len(outside) > 20 and near_mesh(mesh, outside, np.sqrt(3) * pitch).all()
    surface, _ = trimesh.sample.sample_surface(mesh, 2000, seed=2)
    assert inside_boxes(boxes, surface).all()
    # the boxes' volume: the mesh's plus about half a pitch over its surface area
    volume = sum(float(np.prod(2 * b.half_extents)) for b in boxes)
    assert volume >= mesh.volume


def test_a_hole_narrower_than_a_voxel_is_filled():
    """A closed mesh missing one small triangle (not watertight) decomposes as the closed one."""
    pitch = 0.01
    box = trimesh.creation.box(extents=[0.2, 0.1, 0.3])
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.004))
    holed = trimesh.Trimesh(fine.vertices, fine.faces[1:], process=False)
    assert not holed.is_watertight
    a, b = box_decomposition(fine, pitch), box_decomposition(holed, pitch)
    assert [(x.lower.tolist(), x.upper.tolist()) for x in a] == [
        (x.lower.tolist(), x.upper.tolist()) for x in b
    ]
    assert len(a) == 1


# -- goals against the mesh (FCL) --------------------------------------------------------


def back_depth(geometry, poses: np.ndarray) -> np.ndarray:
    """How far ``[N]`` the hull reaches past the raked back's inner face (closed form)."""
    rot = Rotation.from_quat(poses[:, 3:]).as_matrix()
    pts = np.einsum("nij,vj->nvi", rot, geometry.hull_vertices) + poses[:, None, :3]
    return (pts[..., 0] + 0.1 * pts[..., 2]).max(-1) - BACK_PLANE


def test_fcl_rejects_a_hull_in_the_raked_back(bookcase, geometry):
    """Upright bottles near the back of compartment 0: FCL against the mesh collides exactly
    where the hull crosses the slanted face, though the compartment's box holds them."""
    rng = np.random.default_rng(3)
    n = 400
    upright = geometry.poses[0]
    yaw = rng.uniform(-np.pi, np.pi, n)
    quat = (
        Rotation.from_euler("z", yaw[:, None]) * Rotation.from_quat(upright.quaternion)
    ).as_quat()
    xy = rng.uniform([1.0, -0.1], [1.12, 0.1], (n, 2))
    poses = np.column_stack([xy, np.full(n, upright.height + 1e-3), quat])
    depth = back_depth(geometry, poses)
    hit, _ = BoardCollisionChecker(bookcase, geometry).collides(poses)
    clear = np.abs(depth) > 1e-3  # FCL's tolerance band aside
    np.testing.assert_array_equal(hit[clear], depth[clear] > 0)
    inside = bookcase.contains(poses, geometry)
    assert (hit & inside).sum() > 20  # rejected by the slanted face alone, not by the box
    assert (~hit & inside).sum() > 20


def test_goal_samples_clear_the_raked_back(bookcase, geometry):
    import dataclasses

    from skillplan.skills.scenes.goals import generate_goal

    scene = dataclasses.replace(bookcase, goal_samples=1000)
    goal = generate_goal(scene, geometry)
    kept = goal.samples.numpy()
    assert goal.pose_names == ("upright", "front", "back")
    assert back_depth(geometry, kept).max() < 1e-3
    assert scene.contains(kept, geometry).all()
    hit = goal.rejected_collision.numpy()
    behind = back_depth(geometry, hit) > 0
    assert (behind & scene.contains(hit, geometry)).sum() > 5


def test_a_hull_buried_in_a_thick_part_collides(tmp_path, geometry):
    """FCL tests a concave mesh by its triangles: a hull wholly inside its solid is caught
    by the box decomposition."""
    block = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    notch = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    notch.apply_translation([0.6, 0.0, 0.0])
    solid = trimesh.util.concatenate([block, notch])  # concave (two boxes): a BVH in FCL
    solid.apply_translation([1.2, 0.0, 0.3])
    path = write_exact_obj(solid, tmp_path / "block.obj", "test block")
    furniture = load_furniture(
        "mesh", path, Placement(), [([1.55, -0.04, 0.01], [1.64, 0.04, 0.06])], 0.01
    )

    class Scene:
        def __init__(self, boxes):
            self._boxes = boxes

        def collision_parts(self):
            return list(furniture.parts)

        def boxes(self):
            return self._boxes

    upright = geometry.poses[0]
    poses = np.array([[1.2, 0.0, 0.2, *upright.quaternion], [0.5, 0.0, 0.2, *upright.quaternion]])
    fcl_only, _ = BoardCollisionChecker(Scene([]), geometry).collides(poses)
    assert fcl_only.tolist() == [False, False]  # no triangle crossed
    hit, _ = BoardCollisionChecker(Scene(list(furniture.boxes)), geometry).collides(poses)
    assert hit.tolist() == [True, False]


# -- PyBullet ----------------------------------------------------------------------------


def test_a_bottle_dropped_on_a_shelf_rests_on_its_top_face(bookcase, geometry):
    """Dropped in the second compartment, the bottle comes to rest on the first shelf, 0.35 m
    above where it rests on the counter (the shelf's top face): the concave mesh, not its
    convex hull (whose top is at 1.03 m)."""
    obstacles = bookcase.obstacles()
    upright = geometry.poses[0]
    rest = []
    with PushScene(SceneConfig(), obstacles.boxes, meshes=obstacles.meshes) as scene:
        for x, floor in ((0.5, 0.0), (0.92, 0.35)):
            scene.place(np.array([x, 0.0, floor + upright.height + 0.03, *upright.quaternion]))
            for _ in range(240):  # 2 s
                pb.stepSimulation(physicsClientId=scene.client)
            pose = scene.object_pose()
            speed = np.linalg.norm(pb.getBaseVelocity(scene.body, physicsClientId=scene.client)[0])
            assert speed < 1e-3 and abs(pose[0] - x) < 0.005 and abs(pose[1]) < 0.005
            tilt = Rotation.from_quat(pose[3:]) * Rotation.from_quat(upright.quaternion).inv()
            assert np.degrees(np.arccos(abs(tilt.apply([0.0, 0.0, 1.0])[2]))) < 1.0
            rest.append(pose[2])
    assert rest[1] - rest[0] == pytest.approx(0.35, abs=5e-4)


# -- URDF --------------------------------------------------------------------------------

URDF = """<?xml version="1.0"?>
<robot name="shelfunit">
  <link name="base">
    <inertial><origin xyz="0.1 0.05 0.2"/><mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <collision><origin xyz="0.2 0 0.01"/>
      <geometry><box size="0.4 0.5 0.02"/></geometry></collision>
    <collision><origin xyz="0.2 0 0.41"/>
      <geometry><box size="0.4 0.5 0.02"/></geometry></collision>
    <collision><origin xyz="0.39 0.23 0.21"/>
      <geometry><cylinder radius="0.01" length="0.4"/></geometry></collision>
  </link>
  <link name="panel">
    <inertial><origin xyz="0.02 0 0" rpy="0.1 0 0"/><mass value="1"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0.3"/>
      <geometry><mesh filename="{mesh}" scale="1 1 2"/></geometry></collision>
  </link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="panel"/>
    <origin xyz="0.2 -0.24 0.2" rpy="0 0 0"/></joint>
</robot>
"""


def write_urdf(tmp_path: Path, mesh_name: str = "panel.obj", text: str = URDF) -> Path:
    panel = trimesh.creation.box(extents=[0.3, 0.02, 0.1])
    write_exact_obj(panel, tmp_path / "panel.obj", "a panel")
    path = tmp_path / "unit.urdf"
    path.write_text(text.replace("{mesh}", mesh_name))
    return path


def test_urdf_geometry_is_placed_as_the_urdf_says(tmp_path):
    """The parts read back through PyBullet sit where the URDF's frames put them (closed
    form: base pose x joint origin x collision origin; the tilted inertial frame is PyBullet's
    business) and inside PyBullet's own bounds of each link."""
    path = write_urdf(tmp_path)
    position, yaw = [0.8, 0.1, 0.0], 0.4
    parts = urdf_parts(path, position, yaw, 1.0)
    assert [name for name, _ in parts] == ["base/0", "base/1", "base/2", "panel/0"]
    c = pb.connect(pb.DIRECT)
    try:
        quat = Rotation.from_euler("z", yaw).as_quat().tolist()
        body = pb.loadURDF(str(path), position, quat, useFixedBase=True, physicsClientId=c,
                           flags=pb.URDF_USE_IMPLICIT_CYLINDER)  # fmt: skip
        for link, names in ((-1, ("base/0", "base/1", "base/2")), (0, ("panel/0",))):
            lo, hi = (np.array(v) for v in pb.getAABB(body, link, physicsClientId=c))
            meshes = trimesh.util.concatenate([m for n, m in parts if n in names])
            assert np.all(meshes.bounds[0] >= lo - 1e-9) and np.all(meshes.bounds[1] <= hi + 1e-9)
    finally:
        pb.disconnect(physicsClientId=c)
    base = Rotation.from_euler("z", yaw)

    def placed(local: np.ndarray, origin, turn: float = 0.0) -> np.ndarray:
        return base.apply(Rotation.from_euler("z", turn).apply(local) + origin) + position

    shelf = trimesh.creation.box(extents=[0.4, 0.5, 0.02]).vertices
    np.testing.assert_allclose(parts[1][1].vertices, placed(shelf, [0.2, 0.0, 0.41]), atol=1e-9)
    panel = trimesh.creation.box(extents=[0.3, 0.02, 0.1]).vertices * [1.0, 1.0, 2.0]
    got = parts[3][1].vertices
    np.testing.assert_allclose(got, placed(panel, [0.2, -0.24, 0.2], 0.3), atol=1e-6)
    axis = parts[2][1]  # the cylinder: along z, radius 0.01, 0.4 long
    np.testing.assert_allclose(axis.bounds[:, 2], [0.01, 0.41], atol=1e-9)
    centre = placed(np.zeros((1, 3)), [0.39, 0.23, 0.21])[0]
    np.testing.assert_allclose(axis.bounds.mean(0)[:2], centre[:2], atol=1e-3)
    # PyBullet's global scaling scales frames and shapes alike, about the base's origin
    unit, twice = urdf_parts(path, [0, 0, 0], 0.0, 1.0), urdf_parts(path, [0, 0, 0], 0.0, 2.0)
    for (_, a), (_, b) in zip(unit, twice, strict=True):
        np.testing.assert_allclose(b.vertices, 2 * a.vertices, atol=1e-6)


# -- scene files: end to end and bad input -----------------------------------------------

SCENE = """name = "test-bookcase"
description = "a test-written bookcase mesh"
[object]
resting = "upright"
position = [0.66, 0.0]
yaw_deg = 90.0
position_std = 0.005
yaw_std_deg = 2.0
[furniture]
{furniture}
[goal]
compartment = 0
samples = 600
position_std = [0.08, 0.12]
yaw_std_deg = 40.0
seed = 0
min_samples = 50
height_std = 0.003
tilt_std_deg = 3.0
"""

FURNITURE = """mesh = "case.obj"
pitch = 0.01
compartments = [{min = [0.72, -0.25, 0.0], max = [1.12, 0.25, 0.33]}]
"""


def write_case(tmp_path: Path, name: str = "case.obj", scale: float = 1.0) -> Path:
    """A bookcase of boxes and a wedge (its sloped kick strip behind the back), facing -x."""

    def box(lo, hi):
        b = trimesh.creation.box(extents=np.subtract(hi, lo))
        b.apply_translation(np.add(lo, hi) / 2)
        return b

    parts = [
        box([0.72, -0.27, 0.0], [1.14, -0.25, 0.64]),
        box([0.72, 0.25, 0.0], [1.14, 0.27, 0.64]),
        box([1.12, -0.25, 0.0], [1.14, 0.25, 0.64]),
        box([0.72, -0.27, 0.62], [1.14, 0.27, 0.64]),
        box([0.72, -0.25, 0.33], [1.12, 0.25, 0.35]),
    ]
    wedge = trimesh.creation.extrude_triangulation(
        np.array([[1.14, 0.0], [1.2, 0.0], [1.14, 0.1]]), np.array([[0, 1, 2]]), 0.54
    )  # x-y triangle extruded along z, turned to stand along y
    wedge.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    wedge.apply_translation([0.0, 0.27, 0.0])
    mesh = trimesh.util.concatenate([*parts, wedge])
    mesh.apply_scale(scale)
    return write_exact_obj(mesh, tmp_path / name, "a test bookcase")


def write_scene(tmp_path: Path, furniture: str = FURNITURE, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(SCENE.replace("{furniture}", furniture))
    return path


def test_reduced_solve_with_mesh_furniture_end_to_end(tmp_path):
    write_case(tmp_path)
    scene = write_scene(tmp_path)
    out, rrd, png = tmp_path / "solve.json", tmp_path / "solve.rrd", tmp_path / "solve.png"
    subprocess.run(
        [sys.executable, "-m", "skillplan.cli", "solve", "--no-progress", "--scene", str(scene),
         "--reduced", "--max-steps", "1", "--execute", "2", "--json", str(out),
         "--rerun", str(rrd), "--figure", str(png)],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    report = json.loads(out.read_text())
    assert report["scene"] == "test-bookcase" and report["executions"] == 2
    assert 0.0 <= report["executed_success_rate"] <= 1.0
    furniture = report["furniture"]
    assert furniture["kind"] == "mesh" and furniture["pitch"] == 0.01
    assert furniture["file"] == str(tmp_path / "case.obj") and furniture["boxes"] >= 5
    entities = read_rrd(rrd)["entities"]
    for path in ("/world/scene/cabinet", "/world/scene/boxes", "/world/scene/compartment"):
        assert path in entities, path
    assert png.stat().st_size > 10_000


def test_placement_scale_and_a_urdf_scene(tmp_path, geometry):
    """A mesh in millimetres with scale = 0.001, turned and moved, lands where the
    transform puts it; the same scene with a URDF of the shelf unit loads."""
    write_case(tmp_path, "mm.obj", scale=1000.0)
    turned = 'mesh = "mm.obj"\nscale = 0.001\nyaw_deg = 180.0\nposition = [2.6, 0.0, 0.0]\n'
    turned += (
        "pitch = 0.01\ncompartments = [{min = [1.48, -0.25, 0.0], max = [1.88, 0.25, 0.33]}]\n"
    )
    scene = load_scene(write_scene(tmp_path, turned))
    mm = trimesh.load(tmp_path / "mm.obj", process=False, force="mesh")
    expected = mm.vertices * 0.001 * [-1.0, -1.0, 1.0] + [2.6, 0.0, 0.0]
    np.testing.assert_allclose(scene.furniture.mesh.vertices, expected, atol=1e-12)
    write_urdf(tmp_path)
    urdf = 'urdf = "unit.urdf"\nposition = [0.7, 0.0, 0.0]\npitch = 0.01\n'
    urdf += "compartments = [{min = [0.72, -0.22, 0.02], max = [1.09, 0.22, 0.4]}]\n"
    unit = load_scene(write_scene(tmp_path, urdf, "urdf.toml"))
    assert unit.furniture_report()["kind"] == "urdf" and len(unit.collision_parts()) == 4
    assert unit.compartment().lower[2] == pytest.approx(0.02, abs=1e-12)


def test_a_non_watertight_mesh_is_furniture(tmp_path):
    """Static furniture needs no volume: a mesh missing a face loads (FCL and PyBullet
    test its triangles; the decomposition fills what it encloses)."""
    write_case(tmp_path)
    mesh = trimesh.load(tmp_path / "case.obj", process=False, force="mesh")
    open_mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[2:], process=False)
    write_exact_obj(open_mesh, tmp_path / "open.obj", "missing two triangles")
    scene = load_scene(write_scene(tmp_path, FURNITURE.replace("case.obj", "open.obj")))
    assert scene.furniture_report()["watertight"] is False


def test_documented_furniture_table_is_a_valid_scene(tmp_path):
    """The [furniture] example of furniture_scene's docstring, with the cabinet docstring's
    other tables, loads."""
    from skillplan.skills.scenes import cabinet, furniture_scene

    doc = cabinet.__doc__ or ""
    block = doc[doc.index('    name = "cabinet-tall"') : doc.index("Positions of the object")]
    lines = [line[4:] for line in block.rstrip().splitlines()]
    start = lines.index("[cabinet]")
    stop = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("["))
    fdoc = furniture_scene.__doc__ or ""
    fblock = fdoc[fdoc.index("    [furniture]") : fdoc.index("A compartment's min")]
    table = [line[4:] for line in fblock.rstrip().splitlines()]
    path = tmp_path / "documented.toml"
    path.write_text("\n".join([*lines[:start], *table, *lines[stop:]]) + "\n")
    scene = load_scene(path)
    assert scene.num_compartments == 2 and scene.furniture_report()["kind"] == "mesh"


def _bad_cases(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """``{case: (scene file, message)}`` for every bad furniture file."""
    write_case(tmp_path)
    write_case(tmp_path, "mm.obj", scale=1000.0)
    (tmp_path / "empty.obj").write_text("")
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 not a mesh \xff" * 10)
    write_urdf(tmp_path)
    (tmp_path / "broken.urdf").write_text(URDF.replace("</robot>", "").replace("{mesh}", "x"))
    (tmp_path / "nomesh.urdf").write_text(URDF.replace("{mesh}", "gone.obj"))
    (tmp_path / "package.urdf").write_text(URDF.replace("{mesh}", "package://shelf/p.obj"))
    room = "compartments = [{min = [0.72, -0.25, 0.0], max = [1.12, 0.25, 0.33]}]\n"

    def case(mesh: str = "case.obj", lo=(0, 0, 0), hi=(1, 1, 1), extra: str = "") -> str:
        box = f"{{min = {list(lo)}, max = {list(hi)}}}"
        return f'mesh = "{mesh}"\npitch = 0.01\n{extra}compartments = [{box}]\n'

    def urdf(name: str) -> str:
        return f'urdf = "{name}"\n' + room

    cases = {
        "missing mesh": (case("gone.obj"), "gone.obj does not exist"),
        "empty mesh": (case("empty.obj"), "holds no triangles|cannot be read"),
        "unreadable mesh": (case("garbage.stl"), "cannot be read|holds no triangles"),
        "millimetres": (case("mm.obj"), "suggests millimetres; give scale = 0.001"),
        "min above max": (
            case(lo=(1.12, -0.25, 0.0), hi=(0.72, 0.25, 0.33)),
            "min corner .* must be below its max corner",
        ),
        "degenerate": (
            case(lo=(0.72, -0.25, 0.1), hi=(1.12, 0.25, 0.1)),
            "must be below its max corner",
        ),
        "outside the bounds": (
            case(lo=(0.5, -0.25, 0.0), hi=(1.12, 0.25, 0.33)),
            "reaches outside the furniture's bounds",
        ),
        "in the solid": (
            case(lo=(0.72, -0.27, 0.0), hi=(1.14, -0.2, 0.64)),
            r"is \d+% the furniture's solid",
        ),
        "too small for the object": (
            case(lo=(0.72, -0.02, 0.0), hi=(1.12, 0.02, 0.1)),
            "fits goal compartment 0 .* in no resting pose",
        ),
        "object inside the furniture": (
            case(
                lo=(0.66, 0.01, 0.0), hi=(1.06, 0.51, 0.33), extra="position = [-0.06, 0.26, 0]\n"
            ),
            "collides with the object's initial pose",
        ),
        "pitch too fine": (case().replace("0.01", "0.001"), "needs .* voxels"),
        "no compartments": (
            'mesh = "case.obj"\n',
            r"missing \[furniture\] keys \['compartments'\]",
        ),
        "a compartment without max": (
            'mesh = "case.obj"\ncompartments = [{min = [0, 0, 0]}]\n',
            r"compartments\[0\] keys \['max'\]",
        ),
        "mesh and urdf": ('mesh = "case.obj"\nurdf = "unit.urdf"\n' + room, "one of mesh or urdf"),
        "unknown furniture": (
            'mesh = "wardrobe"\n' + room,
            "unknown furniture 'wardrobe'; shipped",
        ),
        "malformed urdf": (urdf("broken.urdf"), "broken.urdf is not valid XML"),
        "urdf names a missing mesh": (urdf("nomesh.urdf"), "mesh 'gone.obj' does not exist"),
        "urdf package path": (urdf("package.urdf"), "package:// paths are not resolved"),
    }
    return {
        name: (str(write_scene(tmp_path, table, f"{i}.toml")), message)
        for i, (name, (table, message)) in enumerate(cases.items())
    }


def test_bad_furniture_is_named(tmp_path):
    for case, (path, message) in _bad_cases(tmp_path).items():
        with pytest.raises(ValueError, match=message) as err:
            load_scene(path)
        text = str(err.value)
        assert path in text and "\n" not in text, case


def test_bad_furniture_exits_2_with_one_line(tmp_path):
    cases = [["--scene", path] for path, _ in _bad_cases(tmp_path).values()]
    both = (SCENES_DIR / "cabinet-tall.toml").read_text() + "[furniture]\nmesh = 'bookcase'\n"
    (tmp_path / "both.toml").write_text(both)
    cases.append(["--scene", str(tmp_path / "both.toml")])
    check_cli_errors(["solve", "--reduced", "--no-progress"], cases)


def test_the_shipped_bookcase_is_the_tools_mesh():
    """data/furniture/bookcase.obj is one closed solid of the documented size."""
    mesh = trimesh.load(FURNITURE_DIR / "bookcase.obj", process=False, force="mesh")
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    np.testing.assert_allclose(mesh.bounds, [[-0.02, -0.29, 0.0], [0.415, 0.29, 1.03]], atol=1e-12)

"""Goal generation for "object in cabinet" (App. E.1).

Independent references: an exact separating-axis test of the convex hull against
each board (NumPy, not FCL), hull vertices placed by SciPy rotations against the
compartment bounds written out from the scene's numbers, and the bottle's
resting-pose classifier for the components' orientations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from skillplan.skills.objects.geometry import ObjectGeometry, classify_poses
from skillplan.skills.scenes.cabinet import Box, CabinetScene, load_scene
from skillplan.skills.scenes.goals import (
    SUPPORT_GAP,
    BoardCollisionChecker,
    GoalSet,
    generate_goal,
)

SAMPLES = 400  # per stable pose (the shipped scenes use 3000)


@pytest.fixture(scope="module")
def geometry() -> ObjectGeometry:
    return ObjectGeometry.load()


def reduced(name: str, **changes) -> CabinetScene:
    return dataclasses.replace(load_scene(name), **{"goal_samples": SAMPLES, **changes})


@pytest.fixture(scope="module")
def tall(geometry) -> tuple[CabinetScene, GoalSet]:
    scene = reduced("cabinet-tall")
    return scene, generate_goal(scene, geometry)


@pytest.fixture(scope="module")
def dense(geometry) -> tuple[CabinetScene, GoalSet]:
    scene = reduced("cabinet-dense")
    return scene, generate_goal(scene, geometry)


def world_hull(geometry: ObjectGeometry, poses: np.ndarray) -> np.ndarray:
    """Hull vertices ``[N, V, 3]`` by SciPy rotations."""
    rot = Rotation.from_quat(poses[:, 3:]).as_matrix()
    return np.einsum("nij,vj->nvi", rot, geometry.hull_vertices) + poses[:, None, :3]


def _axes(geometry: ObjectGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Unique face-normal and edge directions of the hull (object frame)."""
    faces, v = geometry.hull_faces, geometry.hull_vertices
    normals = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    edges = np.concatenate([v[faces[:, i]] - v[faces[:, (i + 1) % 3]] for i in range(3)])
    out = []
    for d in (normals, edges):
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        d = d * np.where(
            d[:, :1] < 0, -1.0, 1.0
        )  # one sign per direction (duplicates are harmless)
        out.append(np.unique(np.round(d, 9), axis=0))
    return out[0], out[1]


def sat_separation(geometry: ObjectGeometry, poses: np.ndarray, box: Box) -> np.ndarray:
    """A separating-axis gap ``[N]`` between the posed hull and ``box``.

    Axes: the box's face normals, the hull's face normals and the cross products of
    the hull's edge directions with the box's axes; two convex polytopes are disjoint
    iff the gap along some axis is positive. Poses whose bounding box clears ``box``
    return that (positive) gap; the others the largest gap over all axes (negative:
    penetrating).
    """
    pts = world_hull(geometry, poses)  # [N, V, 3]
    gap = np.maximum(box.lower - pts.max(1), pts.min(1) - box.upper).max(-1)  # box axes
    near = gap <= 0
    if not near.any():
        return gap
    rot = Rotation.from_quat(poses[near, 3:]).as_matrix()  # [M, 3, 3]
    normals, edges = _axes(geometry)
    n_world = np.einsum("nij,aj->nai", rot, normals)
    e_world = np.einsum("nij,aj->nai", rot, edges)
    crosses = np.cross(e_world[:, :, None, :], np.eye(3)[None, None]).reshape(len(rot), -1, 3)
    axes = np.concatenate([n_world, crosses], 1)
    norm = np.linalg.norm(axes, axis=-1, keepdims=True)
    axes = axes / np.maximum(norm, 1e-12)
    proj = np.einsum("nvi,nai->nav", pts[near], axes)
    box_mid = axes @ box.center
    box_rad = np.abs(axes) @ box.half_extents
    full = np.maximum(box_mid - box_rad - proj.max(-1), proj.min(-1) - box_mid - box_rad)
    full = np.where(norm[..., 0] > 1e-9, full, -np.inf)  # parallel edge/axis pairs drop out
    gap[near] = np.maximum(gap[near], full.max(-1))
    return gap


def clearance(geometry, scene, poses: np.ndarray) -> np.ndarray:
    """Smallest separation ``[N]`` over all boards (negative: penetrating some board)."""
    lifted = poses + np.r_[0, 0, SUPPORT_GAP, 0, 0, 0, 0]
    return np.min([sat_separation(geometry, lifted, b) for b in scene.boards()], axis=0)


def inside_by_hand(geometry, poses, lo, hi) -> np.ndarray:
    pts = world_hull(geometry, poses)
    return np.all((pts >= np.asarray(lo) - 1e-9) & (pts <= np.asarray(hi) + 1e-9), axis=(1, 2))


def test_sat_reference_on_known_cases(geometry):
    """The separating-axis reference agrees with obvious cases and with FCL on a grid."""
    box = Box.from_bounds("b", [0.0, -0.1, 0.0], [0.02, 0.1, 0.5])
    upright = np.array([[x, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] for x in (-0.05, -0.039, 0.03, 0.0601)])
    gaps = sat_separation(geometry, upright, box)  # hull spans x in [-0.04, 0.04]
    np.testing.assert_allclose(gaps, [0.01, -0.001, -0.03, 0.0001], atol=1e-9)


def test_counts_add_up(tall, dense):
    for scene, goal in (tall, dense):
        s = goal.stats
        for name in ("upright", "front", "back"):
            assert s["collision"][name] + s["outside"][name] + s["contained"][name] == SAMPLES
        assert s["collision_checks"] == 3 * SAMPLES and s["seed"] == scene.goal_seed
        assert 0 < s["seconds_per_check"] < 1
        assert len(goal.rejected_collision) == sum(s["collision"].values())
        assert len(goal.rejected_outside) == sum(s["outside"].values())
        assert len(goal.samples) == sum(s["kept"].values()) == len(goal.labels)
        assert goal.samples.dtype == torch.float64


def test_tall_has_an_upright_component_dense_has_none(tall, dense, geometry):
    _, goal = tall
    assert goal.pose_names == ("upright", "front", "back")
    assert goal.mixture.num_components == 3
    _, goal = dense
    assert goal.pose_names == ("front", "back")
    assert goal.mixture.num_components == 2
    assert goal.stats["contained"]["upright"] == 0 and "upright" not in goal.stats["kept"]
    assert set(goal.labels.tolist()) == {1, 2}
    # each component's mode is in the resting pose it was initialised from
    for scene_goal in (tall, dense):
        g = scene_goal[1]
        modes = g.mixture.components.mode.numpy()
        floor = scene_goal[0].compartment().lower[2]
        found = classify_poses(modes[:, 3:], list(geometry.poses), modes[:, 2] - floor)
        assert [geometry.poses[k].name for k in found] == list(g.pose_names)
        np.testing.assert_array_equal(
            g.components.numpy(), [g.pose_names.index(geometry.poses[k].name) for k in g.labels]
        )


@pytest.mark.parametrize("which", ["tall", "dense"])
def test_kept_samples_are_collision_free_and_contained(which, request, geometry):
    scene, goal = request.getfixturevalue(which)
    kept = goal.samples.numpy()
    assert clearance(geometry, scene, kept).min() > -1e-7
    room = scene.compartment()
    top = 0.33 if which == "tall" else 0.12
    y0, y1 = scene.center_y - scene.width / 2, scene.center_y + scene.width / 2
    lo, hi = [scene.opening_x, y0, 0.0], [scene.opening_x + scene.depth, y1, top]
    assert inside_by_hand(geometry, kept, lo, hi).all()
    np.testing.assert_allclose(room.lower, lo, atol=1e-12)
    # every kept sample rests on the floor in the pose of its label
    heights = world_hull(geometry, kept)[..., 2].min(-1)
    np.testing.assert_allclose(heights, 0.0, atol=1e-9)
    found = classify_poses(kept[:, 3:], list(geometry.poses), kept[:, 2], angle_tol_deg=1.0)
    np.testing.assert_array_equal(found, goal.labels.numpy())


@pytest.mark.parametrize("which", ["tall", "dense"])
def test_rejected_samples_really_collide_or_lie_outside(which, request, geometry):
    scene, goal = request.getfixturevalue(which)
    hit = goal.rejected_collision.numpy()
    out = goal.rejected_outside.numpy()
    assert len(hit) > 50 and len(out) > 10
    assert clearance(geometry, scene, hit).max() < 1e-7
    assert clearance(geometry, scene, out).min() > -1e-7
    lo, hi = scene.compartment().lower, scene.compartment().upper
    assert not inside_by_hand(geometry, out, lo, hi).any()


def test_fcl_checker_agrees_with_the_separating_axis_test(geometry):
    """Random poses around the boards of the dense cabinet (most near a board)."""
    scene = load_scene("cabinet-dense")
    rng = np.random.default_rng(5)
    n = 600
    rot = Rotation.random(n, random_state=6)
    xyz = rng.uniform([0.85, -0.35, -0.05], [1.45, 0.35, 0.7], (n, 3))
    poses = np.column_stack([xyz, rot.as_quat()])
    hit, per_check = BoardCollisionChecker(scene, geometry).collides(poses)
    gap = np.min([sat_separation(geometry, poses, b) for b in scene.boards()], axis=0)
    clear = np.abs(gap) > 1e-6  # FCL's tolerance band aside
    np.testing.assert_array_equal(hit[clear], gap[clear] < 0)
    assert 100 < hit.sum() < n - 100 and per_check > 0


def test_goal_on_a_shelf_rests_on_the_board(geometry):
    """Compartment 1 of cabinet-tall: samples touch the shelf top and are not rejected for it."""
    scene = reduced("cabinet-tall", goal_compartment=1)
    goal = generate_goal(scene, geometry)
    assert goal.pose_names == ("upright", "front", "back")
    bottoms = world_hull(geometry, goal.samples.numpy())[..., 2].min(-1)
    np.testing.assert_allclose(bottoms, 0.35, atol=1e-9)  # shelf at 0.33 + board 0.02
    assert clearance(geometry, scene, goal.samples.numpy()).min() > -1e-7
    assert goal.stats["contained"]["upright"] > 0.5 * SAMPLES


def test_log_prob_high_on_kept_low_on_upright_in_dense(dense, geometry):
    scene, goal = dense
    kept = goal.mixture.log_prob(goal.samples)
    room = scene.compartment()
    upright = torch.tensor([[*room.center[:2], room.lower[2], 0.0, 0.0, 0.0, 1.0]])
    upright[0, :2] -= torch.from_numpy(geometry.center_mass[:2])
    low = float(goal.mixture.log_prob(upright))
    assert low < float(torch.quantile(kept, 0.01)) - 100
    # a lying pose at the compartment centre, at the goal's mean yaw, is likely (close to
    # the kept samples' median)
    rest = geometry.poses[1]
    turn = Rotation.from_euler("z", scene.goal_yaw) * Rotation.from_quat(rest.quaternion)
    com = turn.apply(geometry.center_mass)
    floor = room.lower[2]
    lying = torch.tensor([[*(room.center[:2] - com[:2]), floor + rest.height, *turn.as_quat()]])
    assert float(goal.mixture.log_prob(lying)) > float(torch.quantile(kept, 0.5))


def test_same_seed_same_goal(geometry):
    scene = reduced("cabinet-dense", goal_samples=150)
    a, b = generate_goal(scene, geometry), generate_goal(scene, geometry)
    assert torch.equal(a.samples, b.samples) and torch.equal(a.labels, b.labels)
    assert torch.equal(a.mixture.log_weights, b.mixture.log_weights)
    assert torch.equal(a.mixture.components.mode, b.mixture.components.mode)
    c = generate_goal(scene, geometry, seed=scene.goal_seed + 1)
    assert c.stats["seed"] == scene.goal_seed + 1
    assert c.samples.shape != a.samples.shape or not torch.equal(c.samples, a.samples)


def test_no_pose_fits_is_named(geometry):
    scene = reduced("cabinet-dense", goal_position_std=np.array([2.0, 2.0]), goal_min_samples=390)
    with pytest.raises(ValueError, match="no resting pose keeps 390 samples"):
        generate_goal(scene, geometry)


def test_fitted_spread_is_floored_where_samples_have_none(tall):
    """Resting samples have exact height and no tilt: the floors set those spreads."""
    scene, goal = tall
    c = goal.mixture.components
    var = c.position.covariance_matrix.diagonal(dim1=-2, dim2=-1)
    np.testing.assert_allclose(var[:, 2].sqrt(), scene.goal_height_std, rtol=1e-6)
    z = c.orientation.Z
    assert float(z.min()) == pytest.approx(-2 / scene.goal_tilt_std**2)
    # the yaw spread is fitted (not floored): about -2 / (40 deg)^2 for a 40 deg yaw std
    yaw_z = z[:, 2]
    assert bool(((yaw_z > -2 / np.deg2rad(20) ** 2) & (yaw_z < -2 / np.deg2rad(80) ** 2)).all())


def test_goal_yaw_is_centred_on_the_object_unless_the_scene_says_otherwise(tall, geometry):
    scene, goal = tall
    assert scene.goal_yaw == pytest.approx(scene.object_yaw)  # no [goal] yaw_deg: the object's

    def mean_yaw(goal: GoalSet) -> float:
        upright = goal.samples[goal.labels == 0].numpy()  # upright rest: no tilt, yaw only
        yaw = Rotation.from_quat(upright[:, 3:]).as_euler("xyz")[:, 2]
        return float(np.angle(np.exp(1j * yaw).mean()))

    # the kept samples' circular mean yaw sits near the centre (containment trims both sides)
    assert abs(mean_yaw(goal) - scene.goal_yaw) < np.radians(5.0)
    turned = dataclasses.replace(scene, goal_yaw=0.0)
    assert abs(mean_yaw(generate_goal(turned, geometry))) < np.radians(5.0)

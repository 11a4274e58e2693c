"""The shipped bottle, its resting poses, the push skill and its determinism.

Independent references: trimesh's own stable-pose analysis, PyBullet drop tests and
closest-point queries, the quasi-static tipping condition of a pushed box.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from skillplan.skills.data.collect import CollectSpec, fingerprint
from skillplan.skills.objects.bottle import BottleSpec
from skillplan.skills.objects.geometry import ObjectGeometry, classify_poses
from skillplan.skills.objects.poses import ee_quaternion, quat_to_matrix
from skillplan.skills.sim.bullet import pb
from skillplan.skills.sim.sampling import (
    PushSampling,
    principal_yaws,
    push_from_object_frame,
    push_seed,
    randomized_push,
    sample_push,
)
from skillplan.skills.sim.scene import PushScene, SceneConfig, SimConfig, push_profile

UPRIGHT = np.array([0.68, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def scene():
    with PushScene(SceneConfig()) as s:
        yield s


def broadside_push(geometry, height, mu, *, lateral=0.0, axis="y"):
    """A push of the upright bottle at ``height`` against a flat face (y) or narrow end (x)."""
    if axis == "y":
        start = np.array([lateral, -0.025 - 0.03, height])
        step, q = np.array([0.0, 0.14, 0.0]), ee_quaternion(np.pi / 2)
    else:
        start = np.array([-0.04 - 0.03, lateral, height])
        step, q = np.array([0.14, 0.0, 0.0]), ee_quaternion(0.0)
    return push_from_object_frame(
        geometry,
        UPRIGHT,
        np.r_[start, q],
        np.r_[start + step, q],
        counter_friction=mu,
        pusher_friction=0.35,
        speed=0.15,
    )


def test_bottle_mesh_is_watertight_and_sized():
    mesh = ObjectGeometry.load().mesh
    assert mesh.is_watertight and mesh.body_count == 1
    np.testing.assert_allclose(mesh.extents, [0.08, 0.05, 0.25], atol=1e-9)


def test_the_generator_makes_the_shipped_bottle_up_to_triangulation():
    """Any manifold3d release: same solid (volume, area, centre of mass), deterministic."""
    pytest.importorskip("manifold3d")
    from skillplan.skills.objects.bottle_mesh import make_bottle_mesh

    fresh, shipped = make_bottle_mesh(), ObjectGeometry.load().mesh
    assert fresh.is_watertight and fresh.body_count == 1
    assert fresh.volume == pytest.approx(shipped.volume, rel=1e-9)
    assert fresh.area == pytest.approx(shipped.area, rel=1e-9)
    np.testing.assert_allclose(fresh.center_mass, shipped.center_mass, atol=1e-9)
    np.testing.assert_array_equal(fresh.vertices, make_bottle_mesh().vertices)


def test_the_bottle_names_its_three_stable_poses():
    """The shipped TOML's names pick trimesh's three stable poses; their geometry is exact."""
    g = ObjectGeometry.load()
    assert [p.name for p in g.poses] == ["upright", "front", "back"]
    np.testing.assert_allclose(g.poses[0].normal, [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(g.poses[1].normal, [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(g.poses[2].normal, [0, -1, 0], atol=1e-9)
    assert g.poses[0].height == pytest.approx(0.0, abs=1e-9)
    assert g.poses[1].height == pytest.approx(0.025, abs=1e-9)
    # trimesh's drop-probability analysis finds exactly these three supports (upright
    # least likely: without the names the order would be back, front, upright)
    transforms, probs = trimesh.poses.compute_stable_poses(g.mesh)
    normals = np.array([t[:3, :3].T @ [0.0, 0.0, -1.0] for t in transforms])
    assert len(normals) == 3
    for p in g.poses:
        assert np.abs(normals @ p.normal).max() > 1 - 1e-6
    assert g.poses[0].probability == pytest.approx(probs.min())
    assert sum(p.probability for p in g.poses) == pytest.approx(1.0)


def test_each_resting_pose_stays_put_in_pybullet(scene):
    geometry = scene.geometry
    for k, rest in enumerate(geometry.poses):
        pose = np.r_[0.7, 0.05, rest.height, rest.quaternion]
        scene.place(pose)
        scene.settle(max_time=1.5)
        final = scene.object_pose()
        assert classify_poses(final[3:], list(geometry.poses), final[2]) == k
        assert np.linalg.norm(final[:2] - pose[:2]) < 1e-3
        cos = abs(float(np.dot(final[3:], pose[3:])))
        assert 2 * np.degrees(np.arccos(min(cos, 1.0))) < 1.0


def test_pybullet_drops_land_in_the_three_poses(scene):
    rng = np.random.default_rng(0)
    quats = rng.standard_normal((40, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    outcomes = []
    for q in quats:
        scene.place(np.r_[0.7, 0.0, 0.3, q], counter_friction=0.5)
        scene.settle(max_time=4.0)
        outcomes.append(scene.resting(scene.object_pose()))
    counts = np.bincount(np.array(outcomes) + 1, minlength=4)
    assert counts[0] == 0, f"drops ending in no resting pose: {counts}"
    assert counts[2] > 10 and counts[3] > 10  # both flat sides are common landings


def test_low_push_slides_high_push_topples(scene):
    g = scene.geometry
    low = scene.execute(broadside_push(g, 0.02, 0.5))
    assert low.settled and low.final_resting == 0
    assert np.linalg.norm(low.final_pose[:2] - UPRIGHT[:2]) > 0.05  # it slid
    high = scene.execute(broadside_push(g, 0.15, 0.5))
    assert high.settled and high.final_resting == 1  # toppled forward onto its +y face


def test_randomised_pushes_low_slide_middle_split_high_topple(scene):
    g, cfg = scene.geometry, scene.config
    # Face-on central pushes; with counter friction uniform in [0.3, 0.7] the
    # quasi-static tipping height 0.025 / mu spans 0.036 .. 0.083 m, and h = 0.05
    # topples exactly when mu > 0.5: half of the time.
    toppled = {}
    for height in (0.02, 0.05, 0.15):
        start, end = broadside_push(g, height, 0.5).object_frame()
        outcomes = []
        for seed in range(40):
            push = randomized_push(g, cfg.sampling, UPRIGHT, start, end, cfg.pusher_radius, seed)
            lo, hi = cfg.sampling.counter_friction
            assert lo <= push.counter_friction <= hi
            outcomes.append(scene.execute(push).final_resting != 0)
        toppled[height] = float(np.mean(outcomes))
    assert toppled[0.02] == 0.0 and toppled[0.15] == 1.0
    assert 0.25 <= toppled[0.05] <= 0.75, toppled
    again = randomized_push(g, cfg.sampling, UPRIGHT, start, end, cfg.pusher_radius, 39)
    assert np.array_equal(again.exec_end, push.exec_end)


@pytest.mark.parametrize("mu", [0.4, 0.6])
def test_tipping_height_follows_the_quasi_static_condition(scene, mu):
    # A box of half-depth b pushed at height h on a counter with friction mu slides
    # while mu m g h < m g b and tips over its front edge beyond h* = b / mu.
    h_star = 0.025 / mu
    g = scene.geometry
    assert scene.execute(broadside_push(g, h_star - 0.015, mu)).final_resting == 0
    assert scene.execute(broadside_push(g, h_star + 0.015, mu)).final_resting in (1, 2)
    # across the narrow end the lever arm is the half-width 0.04 m; the toppled
    # bottle rolls off its seam onto a flat side.
    h_star = 0.04 / mu
    assert (
        scene.execute(broadside_push(g, h_star - 0.015, mu, axis="x", lateral=2e-3)).final_resting
        == 0
    )
    end = scene.execute(broadside_push(g, h_star + 0.02, mu, axis="x", lateral=2e-3))
    assert end.settled and end.final_resting in (1, 2)


def test_missed_push_is_not_simulated_and_fcl_agrees_with_pybullet(scene):
    g, cfg = scene.geometry, scene.config
    c = pb.connect(pb.DIRECT)  # PyBullet's own distance queries, in a client of their own
    hull = pb.createCollisionShape(
        pb.GEOM_MESH, vertices=(g.hull_vertices - g.center_mass).tolist(), physicsClientId=c
    )
    bottle = pb.createMultiBody(0.0, hull, physicsClientId=c)
    sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=cfg.pusher_radius, physicsClientId=c)
    ball = pb.createMultiBody(0.0, sphere, basePosition=(0, 0, -3), physicsClientId=c)
    hits = misses = 0
    for i in range(60):
        s = sample_push(push_seed(7, i), g, cfg.sampling, cfg.pusher_radius)
        com = s.initial_pose[:3] + quat_to_matrix(s.initial_pose[3:]) @ g.center_mass
        pb.resetBasePositionAndOrientation(bottle, com, s.initial_pose[3:], physicsClientId=c)
        gaps = []
        for t in np.linspace(0.0, 1.0, 200):
            p = s.exec_start + t * (s.exec_end - s.exec_start)
            pb.resetBasePositionAndOrientation(ball, p, (0, 0, 0, 1), physicsClientId=c)
            pts = pb.getClosestPoints(bottle, ball, 0.05, physicsClientId=c)
            gaps.append(min((pt[8] for pt in pts), default=0.05))
        if scene.swept.hits(s.initial_pose, s.exec_start, s.exec_end):
            hits += 1  # the check inflates the pusher by miss_margin
            assert min(gaps) < cfg.miss_margin + 1e-4
        else:
            misses += 1
            assert min(gaps) > -1e-4  # no contact anywhere along the segment
            result = scene.execute(s)
            assert result.steps == 0 and np.array_equal(result.final_pose, s.initial_pose)
    pb.disconnect(physicsClientId=c)
    assert hits > 20 and misses > 5


def test_push_replays_bit_for_bit_whatever_ran_before():
    # Pushes 200..209 of seed 0 in one scene, in order, and each in a fresh scene.
    # Push 205 depended on push 204's leftover contact points before PushScene.place
    # cleared them (restoreState does not restore Bullet's contact manifolds).
    cfg = SceneConfig()
    with PushScene(cfg) as scene:
        g = scene.geometry
        samples = [sample_push(push_seed(0, i), g, cfg.sampling, 0.01) for i in range(200, 210)]
        in_sequence = [scene.execute(s) for s in samples]
    assert sum(r.steps > 0 for r in in_sequence) >= 5
    for s, r in zip(samples, in_sequence, strict=True):
        with PushScene(cfg) as fresh:
            alone = fresh.execute(s)
        assert np.array_equal(alone.final_pose, r.final_pose) and alone.steps == r.steps


def _face_alignment(sample, geometry):
    """(angle to the nearest principal axis, |lateral offset| / half-width) of a push."""
    rot = quat_to_matrix(sample.initial_pose[3:])
    rest = quat_to_matrix(geometry.poses[sample.resting].quaternion)
    d = sample.end - sample.start
    push_yaw = np.arctan2(d[1], d[0])
    body_yaw = np.arctan2((rot @ np.linalg.inv(rest))[1, 0], (rot @ np.linalg.inv(rest))[0, 0])
    axes = principal_yaws(geometry, sample.resting) + body_yaw
    angle = np.abs((push_yaw - axes + np.pi) % (2 * np.pi) - np.pi).min()
    center = sample.initial_pose[:3] + rot @ geometry.center_mass
    n = np.array([-np.sin(push_yaw), np.cos(push_yaw), 0.0])
    half_width = np.abs((geometry.hull_vertices - geometry.center_mass) @ rot.T @ n).max() + 0.01
    return angle, abs((sample.start - center) @ n) / half_width


def test_principal_axes_of_the_upright_bottle_are_its_faces():
    g = ObjectGeometry.load()
    yaws = principal_yaws(g, 0)  # mirror symmetric in y: the axes are x and y exactly
    assert np.allclose(np.sin(2 * yaws), 0.0, atol=1e-9)


def test_focused_pushes_aim_at_the_middle_of_a_face():
    g = ObjectGeometry.load()
    focused = PushSampling(focus=1.0, focus_angle_deg=10.0, focus_offset=0.3)
    aligned = [
        _face_alignment(sample_push(push_seed(3, i), g, focused, 0.01), g) for i in range(300)
    ]
    angle, offset = np.array(aligned).T
    assert angle.max() <= np.radians(10.0) + 1e-9 and offset.max() <= 0.3 + 1e-9
    assert angle.max() > np.radians(8.0) and offset.max() > 0.25  # and fill the band
    # half focused: about half + the uniform pushes that happen to fall in the band
    mixed = PushSampling(focus=0.5)
    hits = [
        a <= np.radians(10.0) + 1e-9 and o <= 0.3 + 1e-9
        for a, o in (
            _face_alignment(sample_push(push_seed(4, i), g, mixed, 0.01), g) for i in range(400)
        )
    ]
    uniform = (4 * 20 / 360) * (0.3 / 1.2)  # chance a uniform push is in the band
    expected = 0.5 + 0.5 * uniform
    assert abs(np.mean(hits) - expected) < 4 * np.sqrt(expected * (1 - expected) / 400)


def test_unfocused_datasets_keep_their_fingerprints():
    spec = CollectSpec(pushes=40000, shard_size=250, noops=5, seed=0)
    assert "focus" not in spec.identity()["scene"]["sampling"]
    # the 40,000 uniform pushes of the previous shipped model (training/README.md)
    assert fingerprint(spec) == "f37f2a30b5625fbece7c24157e2465b686a9a18798138868f1bd2d6951b801e0"
    scene = SceneConfig(sampling=PushSampling(focus=0.25))
    assert fingerprint(CollectSpec(pushes=40000, shard_size=250, noops=5, scene=scene)) != (
        fingerprint(spec)
    )


def test_push_profile_is_a_trapezoid():
    dt = 1 / 120
    s = push_profile(0.2, 0.15, 1.0, dt)
    assert s[-1] == 0.2 and np.all(np.diff(s) >= 0)
    v = np.diff(s, prepend=0.0) / dt
    assert v.max() <= 0.15 + 1e-9
    assert (np.abs(np.diff(v)) / dt)[:-1].max() <= 1.0 + 1e-6  # |a| <= 1 m/s^2
    short = push_profile(0.005, 0.15, 1.0, dt)  # too short to cruise: a triangle
    assert short[-1] == 0.005 and (np.diff(short, prepend=0.0) / dt).max() < 0.15


def test_kuka_pushes_slide_and_topple_like_the_end_effector():
    with PushScene(SceneConfig(pusher="kuka")) as kuka:
        g = kuka.geometry
        push = broadside_push(g, 0.15, 0.5)
        kuka.pusher.reset(push.exec_start, push.exec_quaternion)
        tip, _ = kuka.pusher.tip_pose()  # PyBullet's FK of the IK solution
        assert np.linalg.norm(tip - push.exec_start) < 1e-4
        low = kuka.execute(broadside_push(g, 0.02, 0.5))
        high = kuka.execute(push)
    assert low.final_resting == 0 and low.tracking_error < 5e-3
    assert high.final_resting in (1, 2) and high.tracking_error < 5e-3


def test_bad_scene_input_raises():
    with pytest.raises(ValueError, match="unknown pusher"):
        SceneConfig(pusher="ur5")
    with pytest.raises(ValueError, match="time_step"):
        SimConfig(time_step=0.1)
    with pytest.raises(ValueError, match="depth"):
        BottleSpec(depth=0.1)
    with pytest.raises(ValueError, match="SceneConfig"):
        SceneConfig.from_dict({"pusher": "ee"})


def test_geometry_is_cached_and_consistent():
    g = ObjectGeometry.load()
    assert g is ObjectGeometry.load("bottle")
    assert g.inertia.shape == (3,) and np.all(g.inertia > 0)
    assert g.center_mass[2] == pytest.approx(0.1, abs=0.01)

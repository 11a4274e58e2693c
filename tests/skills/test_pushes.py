"""Push layout and scene costs against the collector's NumPy code and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import ConvexHull

from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.objects.poses import ee_quaternion, to_object_frame
from skillplan.skills.plan.costs import (
    box_penetration,
    box_signed_distance,
    path_penetration,
    pose_penetration,
)
from skillplan.skills.plan.pushes import PushGeometry
from skillplan.skills.sim.sampling import ObjectFrame, PushSampling, place_object, push_segment

RADIUS = 0.01


@pytest.fixture(scope="module")
def geometry() -> ObjectGeometry:
    return ObjectGeometry.load()


@pytest.fixture(scope="module")
def pushes(geometry) -> PushGeometry:
    return PushGeometry(geometry, PushSampling(), RADIUS)


def random_poses(geometry: ObjectGeometry, n: int, rng: np.random.Generator) -> np.ndarray:
    return np.stack(
        [
            place_object(
                geometry, int(rng.integers(3)), rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)
            )
            for _ in range(n)
        ]
    )


def test_segment_matches_the_collectors_layout(geometry, pushes):
    """Batched torch layout == sampling.push_segment (NumPy) with the same height and offset."""
    rng = np.random.default_rng(0)
    s = PushSampling()
    poses = random_poses(geometry, 50, rng)
    low, high = (b.numpy() for b in pushes.bounds())
    theta = rng.uniform(low, high, (50, 5))
    start, end, quat = pushes.segment(torch.from_numpy(poses), torch.from_numpy(theta))
    for i in range(50):
        frame = ObjectFrame.at(geometry, poses[i])
        yaw, h, off, clearance, travel = theta[i]
        n = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        half_width = float(np.abs(frame.rel @ n).max()) + RADIUS
        lo = RADIUS + s.height_margin
        height = lo + (max(lo, s.height_overshoot * frame.top) - lo) * h
        a, b = push_segment(
            frame, yaw, height, off * s.lateral_overshoot * half_width, clearance, travel, RADIUS
        )
        np.testing.assert_allclose(start[i].numpy(), a, atol=1e-12)
        np.testing.assert_allclose(end[i].numpy(), b, atol=1e-12)
        np.testing.assert_allclose(quat[i].numpy(), ee_quaternion(yaw), atol=1e-12)


def test_object_frame_matches_numpy(geometry, pushes):
    rng = np.random.default_rng(1)
    poses = random_poses(geometry, 20, rng)
    start, end = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    quat = np.stack([ee_quaternion(y) for y in rng.uniform(-1, 1, 20)])
    got = PushGeometry.object_frame(*(torch.from_numpy(x) for x in (poses, start, end, quat)))
    for i in range(20):
        want = np.r_[
            to_object_frame(poses[i], start[i], quat[i]), to_object_frame(poses[i], end[i], quat[i])
        ]
        # quaternions are defined up to sign
        sign = np.sign(np.dot(got[i, 3:7].numpy(), want[3:7]))
        np.testing.assert_allclose(got[i, :3].numpy(), want[:3], atol=1e-12)
        np.testing.assert_allclose(sign * got[i, 3:7].numpy(), want[3:7], atol=1e-12)
        np.testing.assert_allclose(got[i, 7:10].numpy(), want[7:10], atol=1e-12)


def test_prepush_penetration(geometry, pushes):
    """Zero for every push in the data's ranges; the hull's exact depth for starts inside it."""
    rng = np.random.default_rng(2)
    poses = torch.from_numpy(random_poses(geometry, 200, rng))
    low, high = pushes.bounds()
    theta = low + (high - low) * torch.rand(200, 5, dtype=torch.float64)
    start, end, quat = pushes.segment(poses, theta)
    push = PushGeometry.object_frame(poses, start, end, quat)
    assert float(pushes.prepush_penetration(push).max()) == 0.0
    # starts inside the hull: penetration = radius + depth, the distance to the nearest
    # facet plane of SciPy's (Qhull's) hull of the same vertices
    hull = ConvexHull(geometry.hull_vertices)
    lo, hi = geometry.hull_vertices.min(0), geometry.hull_vertices.max(0)
    points = rng.uniform(lo, hi, (2000, 3))
    depth = -(points @ hull.equations[:, :3].T + hull.equations[:, 3]).max(1)
    inside, depth = points[depth > 0][:50], depth[depth > 0][:50]
    assert len(inside) == 50
    fake = torch.zeros(len(inside), 14, dtype=torch.float64)
    fake[:, :3] = torch.from_numpy(inside)
    np.testing.assert_allclose(pushes.prepush_penetration(fake).numpy(), RADIUS + depth, atol=1e-9)


def test_box_signed_distance_closed_form():
    centers = torch.tensor([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], dtype=torch.float64)
    halves = torch.tensor([[1.0, 0.5, 0.25], [0.1, 0.1, 0.1]], dtype=torch.float64)
    pts = torch.tensor(
        [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [1.3, 0.9, 0.0], [2.0, 0.0, 0.05]], dtype=torch.float64
    )
    got = box_signed_distance(pts, centers, halves)
    assert got[0, 0] == pytest.approx(-0.25)  # centre: nearest face at z = 0.25
    assert got[1, 0] == pytest.approx(0.5)
    assert got[2, 0] == pytest.approx(np.hypot(0.3, 0.4))  # beyond a corner edge
    assert got[3, 1] == pytest.approx(-0.05)
    # against the clamp form: outside |p - clamp(p)|, inside -(distance to the nearest face)
    lo, hi = np.array([-1.0, -0.5, -0.25]), np.array([1.0, 0.5, 0.25])
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.5, 1.5, (200, 3))
    inside = np.all((p > lo) & (p < hi), axis=1)
    want = np.where(
        inside,
        -np.minimum(p - lo, hi - p).min(1),
        np.linalg.norm(p - np.clip(p, lo, hi), axis=1),
    )
    got = box_signed_distance(torch.from_numpy(p), centers[:1], halves[:1])[:, 0]
    np.testing.assert_allclose(got.numpy(), want, atol=1e-7)
    depth = box_penetration(torch.from_numpy(p), centers[:1], halves[:1])[:, 0]
    np.testing.assert_allclose(depth.numpy(), np.maximum(-want, 0.0), atol=1e-12)


def test_path_and_object_penetration():
    centers = torch.tensor([[1.0, 0.0, 0.5]], dtype=torch.float64)
    halves = torch.tensor([[0.1, 0.5, 0.5]], dtype=torch.float64)
    start = torch.tensor([[0.0, 0.0, 0.3], [0.0, 0.0, 0.3], [0.0, 0.0, 0.005]], dtype=torch.float64)
    end = torch.tensor([[0.85, 0.0, 0.3], [1.0, 0.0, 0.3], [0.5, 0.0, 0.005]], dtype=torch.float64)
    got = path_penetration(start, end, 0.01, centers, halves, points=11)
    assert got[0] == 0.0  # stops 5 cm before the wall
    assert got[1] == pytest.approx(0.11)  # ends at the wall's centre plane: 0.1 + radius
    assert got[2] == pytest.approx(0.005)  # grazes the counter by 5 mm
    # a two-vertex "hull", placed without a turn and turned a half turn about z
    hull = torch.tensor([[0.0, 0.0, 0.1], [0.95, 0.0, 0.2]], dtype=torch.float64)
    poses = torch.tensor(
        [
            [0.0, 0.0, 0.0, 0, 0, 0, 1],
            [-0.45, 0.0, -0.102, 0, 0, 0, 1],
            [1.9, 0.0, 0.0, 0, 0, 1, 0],
        ],
        dtype=torch.float64,
    )
    got = pose_penetration(hull, hull.mean(0), poses, centers, halves)
    np.testing.assert_allclose(got.numpy(), [0.05, 0.002, 0.05], atol=1e-12)


def brute_path(start, end, radius, centers, halves, points=16):
    """Every path point against every box and the counter: no bounding-box pre-check."""
    t = torch.linspace(0, 1, points, dtype=start.dtype)
    path = start.unsqueeze(-2) + t.unsqueeze(-1) * (end - start).unsqueeze(-2)
    depth = torch.maximum(
        radius - path[..., 2], radius - box_signed_distance(path, centers, halves).amin(-1)
    )
    return depth.amax(-1).clamp_min(0)


def brute_object(verts, centers, halves):
    depth = torch.maximum(-verts[..., 2], box_penetration(verts, centers, halves).amax(-1))
    return depth.amax(-1).clamp_min(0)


def test_pre_checked_penetration_equals_the_full_computation(geometry, pushes):
    """Random hulls and paths around a dense cabinet: the bounding-box pre-checks skip
    only what cannot touch a box (some near, some far, some touching a face exactly)."""
    from skillplan.skills.scenes.cabinet import load_scene

    boxes = load_scene("cabinet-dense").boxes()
    centers = torch.tensor(np.stack([b.center for b in boxes]), dtype=torch.float64)
    halves = torch.tensor(np.stack([b.half_extents for b in boxes]), dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    lo, hi = centers.amin(0) - 0.2, centers.amax(0) + 0.2
    n = 4000
    origin = lo + (hi - lo) * torch.rand(n, 3, generator=gen, dtype=torch.float64)
    quat = torch.nn.functional.normalize(
        torch.randn(n, 4, generator=gen, dtype=torch.float64), dim=-1
    )
    poses = torch.cat([origin, quat], -1)
    verts = pushes.world_hull(poses)  # [n, V, 3]
    poses[0, :3] += (centers[0] + halves[0]) - verts[0].amin(0)  # touches a corner
    verts = pushes.world_hull(poses)
    full = brute_object(verts, centers, halves)
    fast = pose_penetration(pushes.hull, pushes.com, poses, centers, halves)
    assert 0 < int((full > 0).sum()) < n  # both kinds of case occur
    torch.testing.assert_close(fast, full, rtol=0, atol=1e-15)  # a vertex's last bit
    start = lo + (hi - lo) * torch.rand(n, 3, generator=gen, dtype=torch.float64)
    end = start + 0.3 * torch.randn(n, 3, generator=gen, dtype=torch.float64)
    full = brute_path(start, end, 0.01, centers, halves)
    fast = path_penetration(start, end, 0.01, centers, halves)
    assert 0 < int((full > 0).sum()) < n
    torch.testing.assert_close(fast, full, rtol=0, atol=1e-15)  # an endpoint's last bit


def test_misalignment_is_the_angle_to_the_nearest_principal_axis(geometry, pushes):
    axes = pushes.axes  # columns; orthonormal, and y is one of them (mirror symmetry)
    torch.testing.assert_close(axes.T @ axes, torch.eye(3, dtype=axes.dtype))
    assert float(axes[1].abs().max()) == pytest.approx(1.0, abs=1e-9)
    angle = torch.linspace(-np.pi, np.pi, 37, dtype=torch.float64)
    nearest = torch.minimum(angle.abs() % (np.pi / 2), np.pi / 2 - angle.abs() % (np.pi / 2))
    start = torch.tensor([0.01, -0.02, 0.03], dtype=torch.float64).expand(37, 3)
    q = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64).expand(37, 4)
    for lead, side in ((0, 1), (2, 0), (1, 2)):  # pushes turned in each principal plane
        d = torch.cos(angle)[:, None] * axes[:, lead] + torch.sin(angle)[:, None] * axes[:, side]
        push = torch.cat([start, q, start + 0.2 * d, q], -1)
        torch.testing.assert_close(pushes.misalignment(push), torch.sin(nearest) ** 2)

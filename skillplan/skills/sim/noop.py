"""No-op augmentation (App. E.4): pushes whose swept end effector misses the object.

The planner exploits a model that has never seen a push that misses (Fig. 10c of
the paper): it predicts motion where there is none. For every nominal push
instance we therefore add ``N`` (5 in the paper) synthetic pushes from the same
initial pose whose swept pusher, a capsule of the pusher's radius around the
segment, does not touch the object, with final pose = initial pose. The check is
an FCL (python-fcl) collision test of that capsule against the object's convex
hull, the very shape the simulator collides with, so a push certified as a miss
here cannot touch the simulated bottle either.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
from numpy.typing import NDArray

from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.objects.poses import ee_quaternion, quat_to_matrix
from skillplan.skills.sim.sampling import (
    PushSample,
    PushSampling,
    draw_noop_candidate,
    object_frame_at,
)

__all__ = ["NoopPush", "SweptVolumeCheck", "sample_noops", "sample_noops_fast"]


class SweptVolumeCheck:
    """FCL test of a swept spherical pusher (a capsule) against the object's hull.

    Args:
        geometry: the bottle; its convex hull (object frame) is the obstacle.
        radius: capsule radius (m): the pusher's radius plus a safety margin.
    """

    def __init__(self, geometry: ObjectGeometry, radius: float) -> None:
        verts = geometry.hull_vertices
        faces = np.hstack([np.full((len(geometry.hull_faces), 1), 3), geometry.hull_faces])
        self._object = fcl.CollisionObject(fcl.Convex(verts, len(faces), faces.ravel()))
        self._request = fcl.CollisionRequest()
        self.radius = float(radius)
        center = (verts.min(axis=0) + verts.max(axis=0)) / 2
        self._center = tuple(float(v) for v in center)
        self._reach = float(np.linalg.norm(verts - center, axis=1).max()) + self.radius

    def hits(self, object_pose: NDArray[np.float64], start: NDArray, end: NDArray) -> bool:
        """Whether the capsule ``start -> end`` (world) touches the object at ``object_pose``."""
        rot_t = quat_to_matrix(object_pose[3:]).T
        a = rot_t @ (np.asarray(start) - object_pose[:3])
        b = rot_t @ (np.asarray(end) - object_pose[:3])
        return self.hits_local(a, b)

    def hits_local(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Like :meth:`hits` with the segment ``a -> b`` given in the object frame.

        Segments farther from the hull's bounding sphere than the capsule radius
        miss without asking FCL; the others are tested exactly, the capsule placed
        by the rotation taking its axis ``z`` onto the segment direction.
        """
        ax, ay, az = float(a[0]), float(a[1]), float(a[2])
        dx, dy, dz = float(b[0]) - ax, float(b[1]) - ay, float(b[2]) - az
        cx, cy, cz = self._center
        length2 = dx * dx + dy * dy + dz * dz
        t = 0.0 if length2 < 1e-18 else ((cx - ax) * dx + (cy - ay) * dy + (cz - az) * dz) / length2
        t = min(1.0, max(0.0, t))
        px, py, pz = ax + t * dx - cx, ay + t * dy - cy, az + t * dz - cz
        if px * px + py * py + pz * pz > self._reach * self._reach:
            return False
        length = length2**0.5
        if length < 1e-9:
            probe = fcl.CollisionObject(
                fcl.Sphere(self.radius), fcl.Transform(np.array([ax, ay, az]))
            )
        else:
            ux, uy, uz = dx / length, dy / length, dz / length
            w = 1.0 + uz  # quaternion (w, x, y, z) = (1 + z.u, z x u), normalised
            if w < 1e-9:
                quat = np.array([0.0, 1.0, 0.0, 0.0])
            else:
                norm = (w * w + ux * ux + uy * uy) ** 0.5
                quat = np.array([w / norm, -uy / norm, ux / norm, 0.0])
            mid = np.array([ax + dx / 2, ay + dy / 2, az + dz / 2])
            probe = fcl.CollisionObject(fcl.Capsule(self.radius, length), fcl.Transform(quat, mid))
        return fcl.collide(self._object, probe, self._request, fcl.CollisionResult()) > 0


@dataclass(frozen=True, eq=False)
class NoopPush:
    """A synthetic push that misses: world ``start``/``end`` ``[3]``, ``quaternion`` ``[4]``."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    height: float


def sample_noops(
    sample: PushSample,
    count: int,
    geometry: ObjectGeometry,
    sampling: PushSampling,
    check: SweptVolumeCheck,
    pusher_radius: float,
    *,
    max_tries: int = 1000,
) -> list[NoopPush]:
    """``count`` random pushes about ``sample``'s initial pose that miss the object.

    Drawn from ``default_rng([sample.seed, 1])``, so they replay from the push seed.
    Candidates come from :func:`~skillplan.skills.sim.sampling.draw_noop_candidate`
    (for a pusher of ``pusher_radius``) and are rejected when ``check`` finds the
    swept capsule touching the hull. No-ops 1, 3, 5, ... are near misses (drawn
    from the nominal push distribution), 2, 4, ... from the wide distribution, so
    the model sees both pushes that just miss and pushes that start elsewhere.

    Raises:
        RuntimeError: if fewer than ``count`` misses turn up in ``max_tries`` draws.
    """
    rng = np.random.default_rng([sample.seed, 1])
    pose = sample.initial_pose
    frame = object_frame_at(geometry, pose)
    rot_t = quat_to_matrix(pose[3:]).T
    out: list[NoopPush] = []
    for _ in range(max_tries):
        if len(out) == count:
            return out
        near = len(out) % 2 == 0
        start, end, quat, height = draw_noop_candidate(rng, frame, sampling, pusher_radius, near)
        if not check.hits_local(rot_t @ (start - pose[:3]), rot_t @ (end - pose[:3])):
            out.append(NoopPush(start, end, quat, height))
    if len(out) == count:
        return out
    raise RuntimeError(f"found only {len(out)} of {count} no-op pushes in {max_tries} draws")


def sample_noops_fast(
    sample: PushSample,
    count: int,
    geometry: ObjectGeometry,
    sampling: PushSampling,
    check: SweptVolumeCheck,
    pusher_radius: float,
    *,
    max_tries: int = 1000,
    block: int = 16,
) -> list[NoopPush]:
    """:func:`sample_noops` in fewer NumPy calls: the same no-ops, bit for bit.

    Every candidate of :func:`~skillplan.skills.sim.sampling.draw_noop_candidate` takes
    five uniforms (near: yaw, height, offset, clearance, travel; wide: yaw, radius,
    angle, height, travel), here drawn ``block`` candidates at a time (the generator
    is the push's own, so drawing ahead changes no value) and mapped to their
    ranges by the same arithmetic as ``Generator.uniform``; the direction's sine and
    cosine are computed once per candidate, constants once per push, and the
    end-effector quaternion only for accepted candidates.
    """
    rng = np.random.default_rng([sample.seed, 1])
    pose = sample.initial_pose
    frame = object_frame_at(geometry, pose)
    rot_t = quat_to_matrix(pose[3:]).T
    s, r = sampling, pusher_radius
    rel, center, origin = frame.rel, frame.center, pose[:3]
    span = np.deg2rad(s.direction_range_deg)
    low = r + s.height_margin
    high = max(low, s.height_overshoot * frame.top)
    (c0, c1), (t0, t1) = s.clearance, s.travel
    out: list[NoopPush] = []
    tries = 0
    while len(out) < count and tries < max_tries:
        for u in rng.random((min(block, max_tries - tries), 5)).tolist():
            tries += 1
            yaw = (-1.0 + 2.0 * u[0]) * span
            sin, cos = np.sin(yaw), np.cos(yaw)
            along = np.array([cos, sin, 0.0])
            if len(out) % 2 == 0:  # near: the nominal push distribution
                height = low + (high - low) * u[1] ** s.height_power
                across = np.array([-sin, cos, 0.0])
                half_width = float(np.abs(rel @ across).max()) + r
                offset = (-1.0 + 2.0 * u[2]) * s.lateral_overshoot * half_width
                clearance, travel = c0 + (c1 - c0) * u[3], t0 + (t1 - t0) * u[4]
                back = float((-(rel @ along)).max())
                start = center + (-(back + r + clearance)) * along + offset * across
                start[2] = height
                end = start + (clearance + travel) * along
            else:  # wide: anywhere within noop_radius of the object
                radius = s.noop_radius * np.sqrt(u[1])
                angle = -np.pi + (np.pi - -np.pi) * u[2]
                height = low + (s.noop_height - low) * u[3]
                start = center + radius * np.array([np.cos(angle), np.sin(angle), 0.0])
                start[2] = height
                end = start + (t0 + (t1 - t0) * u[4]) * along
            if not check.hits_local(rot_t @ (start - origin), rot_t @ (end - origin)):
                out.append(NoopPush(start, end, ee_quaternion(yaw), float(height)))
                if len(out) == count:
                    return out
    if len(out) == count:
        return out
    raise RuntimeError(f"found only {len(out)} of {count} no-op pushes in {max_tries} draws")

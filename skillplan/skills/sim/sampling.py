"""Initial poses, push parameters and domain randomisation, drawn from one seed per push.

A push is a straight end-effector segment (Sec. 8.5: "a pushing skill parameterized
by the start and end poses of the robot's end-effector in the coordinate frame of
the object"). It is drawn relative to the object's resting pose: the object rests
upright or on one of its flat sides (uniformly) at a uniform position and yaw in
the counter region, and the push comes from a world direction within
``direction_range_deg`` of ``+x`` (away from the arm's base at the world origin) at
a height, lateral offset, clearance and travel drawn below. The end effector's
``z`` axis points along the push and its ``x`` axis down.

Domain randomisation (the aleatoric uncertainty of App. E.3): counter and pusher
friction, and execution noise on the push's height, lateral offset, direction and
speed; the data record the nominal (commanded) push, the simulator executes the
noisy one. Everything is drawn from ``numpy.random.default_rng(seed)`` in a fixed
order, so a push replays from its seed alone. Poses are ``[7]`` = position +
quaternion xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from skillplan.skills.objects.geometry import ObjectGeometry, classify_poses
from skillplan.skills.objects.poses import (
    ee_quaternion,
    quat_multiply,
    quat_to_matrix,
    yaw_quaternion,
)
from skillplan.skills.objects.poses import to_object_frame as to_object_frame
from skillplan.skills.sim.push_sampling import PushSampling

__all__ = [
    "ObjectFrame",
    "PushSample",
    "PushSampling",
    "draw_noop_candidate",
    "object_frame_at",
    "place_object",
    "principal_yaws",
    "push_from_object_frame",
    "push_seed",
    "push_segment",
    "randomized_push",
    "sample_push",
    "to_object_frame",
]


@dataclass(frozen=True, eq=False)
class PushSample:
    """One push instance: initial pose, nominal push, executed push and randomisation.

    Attributes:
        seed: the seed it was drawn from.
        resting: index of the initial resting pose (0 upright, 1 front, 2 back).
        initial_pose: ``[7]`` world pose of the object frame (origin at the bottom).
        start, end: ``[3]`` nominal end-effector positions (world).
        quaternion: ``[4]`` nominal end-effector orientation (world).
        height: nominal push height above the counter.
        exec_start, exec_end, exec_quaternion: the executed (noisy) segment.
        speed: executed speed (m/s).
        counter_friction, pusher_friction: the friction coefficients drawn.
    """

    seed: int
    resting: int
    initial_pose: NDArray[np.float64]
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    height: float
    exec_start: NDArray[np.float64]
    exec_end: NDArray[np.float64]
    exec_quaternion: NDArray[np.float64]
    speed: float
    counter_friction: float
    pusher_friction: float

    def object_frame(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Nominal start and end end-effector poses ``[7]`` in the initial object frame."""
        return (
            to_object_frame(self.initial_pose, self.start, self.quaternion),
            to_object_frame(self.initial_pose, self.end, self.quaternion),
        )


def push_seed(dataset_seed: int, index: int) -> int:
    """The seed of push ``index`` of a dataset: 63 bits from ``SeedSequence([seed, index])``."""
    state = np.random.SeedSequence([int(dataset_seed), int(index)]).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))


@dataclass(frozen=True, eq=False)
class ObjectFrame:
    """The object at a pose: where its centre of mass is and how far its hull extends."""

    center: NDArray[np.float64]  # [3] centre of mass (world)
    rel: NDArray[np.float64]  # [V, 3] hull vertices relative to the centre of mass (world axes)
    top: float  # height of the highest hull point above the counter

    @classmethod
    def at(cls, geometry: ObjectGeometry, pose: NDArray[np.float64]) -> ObjectFrame:
        """The frame of ``geometry`` at world ``pose`` ``[7]``."""
        rot = quat_to_matrix(pose[3:])
        center = pose[:3] + rot @ geometry.center_mass
        rel = (geometry.hull_vertices - geometry.center_mass) @ rot.T
        return cls(center=center, rel=rel, top=float((center[2] + rel[:, 2]).max()))


def place_object(
    geometry: ObjectGeometry, resting: int, xy: NDArray, yaw: float
) -> NDArray[np.float64]:
    """World pose ``[7]`` of the object resting in pose ``resting`` with its COM above ``xy``."""
    rest = geometry.poses[resting]
    quat = quat_multiply(yaw_quaternion(yaw), rest.quaternion)
    com = quat_to_matrix(quat) @ geometry.center_mass
    return np.concatenate([[xy[0] - com[0], xy[1] - com[1], rest.height], quat])


def push_segment(
    frame: ObjectFrame,
    yaw: float,
    height: float,
    offset: float,
    clearance: float,
    travel: float,
    radius: float,
) -> tuple[NDArray, NDArray]:
    """Start and end points ``[3]`` of a push of world yaw ``yaw`` across the object's extent.

    The pusher (radius ``radius``) starts ``clearance`` behind the object's hull along
    the push direction, ``offset`` to its left, at ``height``, and travels
    ``clearance + travel``.
    """
    u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    n = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    back = float((-(frame.rel @ u)).max())
    start = frame.center + (-(back + radius + clearance)) * u + offset * n
    start[2] = height
    return start, start + (clearance + travel) * u


def _draw_push(
    rng: np.random.Generator,
    frame: ObjectFrame,
    s: PushSampling,
    radius: float,
    yaw: float | None = None,
    lateral: float | None = None,
) -> tuple[float, float, float, float, float]:
    """(yaw, height, lateral offset, clearance, travel) from the nominal push distribution.

    ``yaw`` (if given) was drawn already; ``lateral`` replaces ``lateral_overshoot``.
    """
    if yaw is None:
        yaw = rng.uniform(-1.0, 1.0) * np.deg2rad(s.direction_range_deg)
    lo = radius + s.height_margin
    hi = max(lo, s.height_overshoot * frame.top)
    height = lo + (hi - lo) * rng.uniform() ** s.height_power
    n = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    half_width = float(np.abs(frame.rel @ n).max()) + radius
    spread = s.lateral_overshoot if lateral is None else lateral
    offset = rng.uniform(-1.0, 1.0) * spread * half_width
    return yaw, height, offset, rng.uniform(*s.clearance), rng.uniform(*s.travel)


def principal_yaws(geometry: ObjectGeometry, resting: int) -> NDArray[np.float64]:
    """World yaws ``[4]`` of the principal horizontal axes (both signs) of the object
    resting in pose ``resting`` at yaw 0: the eigenvectors of its hull's horizontal
    second moments (for the upright bottle the normals of its broad and narrow faces;
    lying, its long axis and across it)."""
    rot = quat_to_matrix(geometry.poses[resting].quaternion)
    xy = (geometry.hull_vertices @ rot.T)[:, :2]
    _, vectors = np.linalg.eigh(np.cov(xy.T))
    first = [float(np.arctan2(v[1], v[0])) for v in vectors.T]
    return np.array([*first, *(a + np.pi for a in first)])


def _draw_pose_and_push(
    rng: np.random.Generator, geometry: ObjectGeometry, s: PushSampling, radius: float
) -> tuple[int, NDArray[np.float64], ObjectFrame, tuple[float, float, float, float, float]]:
    """Resting pose index, world pose, its frame and the push parameters of one push.

    With ``focus > 0`` one more uniform decides whether the push is focused (see
    :class:`PushSampling`); with ``focus == 0`` the draws are those of datasets
    collected before focusing existed, so their pushes replay from their seeds.
    """
    resting = int(rng.integers(len(geometry.poses)))
    xy = rng.uniform(s.region_low, s.region_high)
    if s.focus > 0 and rng.uniform() < s.focus:
        yaw = rng.uniform(-1.0, 1.0) * np.deg2rad(s.direction_range_deg)
        axis = principal_yaws(geometry, resting)[rng.integers(4)]
        turn = rng.uniform(-1.0, 1.0) * np.deg2rad(s.focus_angle_deg)
        pose = place_object(geometry, resting, xy, float(yaw - axis - turn))
        frame = ObjectFrame.at(geometry, pose)
        return resting, pose, frame, _draw_push(rng, frame, s, radius, yaw, s.focus_offset)
    pose = place_object(geometry, resting, xy, rng.uniform(-np.pi, np.pi))
    frame = ObjectFrame.at(geometry, pose)
    return resting, pose, frame, _draw_push(rng, frame, s, radius)


def object_frame_at(geometry: ObjectGeometry, pose: NDArray[np.float64]) -> ObjectFrame:
    """The object's extent at world ``pose`` ``[7]`` (input to :func:`draw_noop_candidate`)."""
    return ObjectFrame.at(geometry, pose)


def push_from_object_frame(
    geometry: ObjectGeometry,
    initial_pose: NDArray[np.float64],
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    *,
    counter_friction: float,
    pusher_friction: float,
    speed: float,
    seed: int = 0,
) -> PushSample:
    """A push given as end-effector poses in the object frame, executed without noise.

    This is how a planner's push (parameters in the object frame, Sec. 8.5) is run
    in the simulator, and how tests set up pushes of a chosen height.

    Args:
        geometry: the bottle.
        initial_pose: ``[7]`` world pose of the object.
        start, end: ``[7]`` end-effector poses in the object frame.
        counter_friction, pusher_friction: friction coefficients.
        speed: pusher speed (m/s).
        seed: recorded in the sample (the execution itself is deterministic).
    """
    pose = np.asarray(initial_pose, dtype=np.float64)
    rot = quat_to_matrix(pose[3:])
    a = pose[:3] + rot @ np.asarray(start[:3], dtype=np.float64)
    b = pose[:3] + rot @ np.asarray(end[:3], dtype=np.float64)
    quat = quat_multiply(pose[3:], start[3:])
    resting = int(classify_poses(pose[3:], list(geometry.poses), pose[2]))
    return PushSample(
        seed=int(seed),
        resting=resting,
        initial_pose=pose,
        start=a,
        end=b,
        quaternion=quat,
        height=float(a[2]),
        exec_start=a,
        exec_end=b,
        exec_quaternion=quat,
        speed=float(speed),
        counter_friction=float(counter_friction),
        pusher_friction=float(pusher_friction),
    )


def randomized_push(
    geometry: ObjectGeometry,
    sampling: PushSampling,
    initial_pose: NDArray[np.float64],
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    pusher_radius: float,
    seed: int,
) -> PushSample:
    """A given object-frame push under the dataset's domain randomisation.

    Draws the frictions and the execution noise of :func:`sample_push` (height,
    lateral offset, direction about the start point, speed) around the nominal
    push ``start -> end``, so that executing it many times with different seeds
    gives the simulator's outcome distribution for that push (e.g. the topple
    frequency of a middle push, or a planner's success rate).

    Args:
        geometry: the bottle.
        sampling: the randomisation ranges.
        initial_pose: ``[7]`` world pose of the object.
        start, end: ``[7]`` end-effector poses in the object frame.
        pusher_radius: the pusher's radius (m), the lowest executed height.
        seed: seed of the randomisation.
    """
    s = sampling
    nominal = push_from_object_frame(
        geometry,
        initial_pose,
        start,
        end,
        counter_friction=0.0,
        pusher_friction=0.0,
        speed=s.speed,
        seed=seed,
    )
    rng = np.random.default_rng([int(seed), 2])
    counter_friction = rng.uniform(*s.counter_friction)
    pusher_friction = rng.uniform(*s.pusher_friction)
    turn = np.deg2rad(s.noise_direction_deg) * rng.standard_normal()
    height = max(pusher_radius, nominal.height + s.noise_height * rng.standard_normal())
    lateral = s.noise_lateral * rng.standard_normal()
    speed = s.speed * rng.uniform(1.0 - s.noise_speed, 1.0 + s.noise_speed)
    d = nominal.end - nominal.start
    yaw = float(np.arctan2(d[1], d[0]))
    a = nominal.start + lateral * np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    a[2] = height
    c, sn = np.cos(turn), np.sin(turn)
    b = a + np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1], d[2]])
    return replace(
        nominal,
        exec_start=a,
        exec_end=b,
        exec_quaternion=quat_multiply(yaw_quaternion(turn), nominal.quaternion),
        speed=float(speed),
        counter_friction=float(counter_friction),
        pusher_friction=float(pusher_friction),
    )


def sample_push(
    seed: int,
    geometry: ObjectGeometry,
    sampling: PushSampling,
    pusher_radius: float,
    execution: int | None = None,
) -> PushSample:
    """Draw one push instance (initial pose, nominal and executed push, frictions).

    Args:
        seed: the push's seed (e.g. :func:`push_seed`); the same seed gives the same push.
        geometry: the bottle.
        sampling: the push distribution.
        pusher_radius: radius of the pusher's tip (m).
        execution: if given, the randomisation (frictions, execution noise, speed)
            is drawn from ``default_rng([seed, 3, execution])`` instead of the
            push's own stream: the same nominal push executed afresh, under
            exactly the dataset's randomisation (the simulator's outcome
            distribution for that push, App. E.3).
    """
    s = sampling
    rng = np.random.default_rng(seed)
    resting, pose, frame, drawn = _draw_pose_and_push(rng, geometry, s, pusher_radius)
    yaw, height, offset, clearance, travel = drawn
    start, end = push_segment(frame, yaw, height, offset, clearance, travel, pusher_radius)
    if execution is not None:
        rng = np.random.default_rng([int(seed), 3, int(execution)])
    counter_friction = rng.uniform(*s.counter_friction)
    pusher_friction = rng.uniform(*s.pusher_friction)
    e_yaw = yaw + np.deg2rad(s.noise_direction_deg) * rng.standard_normal()
    e_height = max(pusher_radius, height + s.noise_height * rng.standard_normal())
    e_offset = offset + s.noise_lateral * rng.standard_normal()
    speed = s.speed * rng.uniform(1.0 - s.noise_speed, 1.0 + s.noise_speed)
    e_start, e_end = push_segment(
        frame, e_yaw, e_height, e_offset, clearance, travel, pusher_radius
    )
    return PushSample(
        seed=int(seed),
        resting=resting,
        initial_pose=pose,
        start=start,
        end=end,
        quaternion=ee_quaternion(yaw),
        height=float(height),
        exec_start=e_start,
        exec_end=e_end,
        exec_quaternion=ee_quaternion(e_yaw),
        speed=float(speed),
        counter_friction=float(counter_friction),
        pusher_friction=float(pusher_friction),
    )


def draw_noop_candidate(
    rng: np.random.Generator,
    frame: ObjectFrame,
    sampling: PushSampling,
    pusher_radius: float,
    near: bool,
) -> tuple[NDArray, NDArray, NDArray, float]:
    """A random push about the object at ``frame``, for the no-op check (App. E.4).

    ``near`` proposals come from the nominal push distribution (its misses pass
    just above or beside the object); the others from a wide one that starts
    anywhere within ``noop_radius`` of the object (e.g. in front of it, pushing
    away). Returns world ``start``, ``end``, end-effector quaternion and height.
    """
    s = sampling
    if near:
        yaw, height, offset, clearance, travel = _draw_push(rng, frame, s, pusher_radius)
        start, end = push_segment(frame, yaw, height, offset, clearance, travel, pusher_radius)
    else:
        yaw = rng.uniform(-1.0, 1.0) * np.deg2rad(s.direction_range_deg)
        radius, angle = s.noop_radius * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
        height = rng.uniform(pusher_radius + s.height_margin, s.noop_height)
        start = frame.center + radius * np.array([np.cos(angle), np.sin(angle), 0.0])
        start[2] = height
        end = start + rng.uniform(*s.travel) * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return start, end, ee_quaternion(yaw), float(height)

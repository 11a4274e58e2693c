"""The settings of the push distribution (:class:`PushSampling`; the draws are
:mod:`skillplan.skills.sim.sampling`), without NumPy: ``skillplan collect --focus``
is checked before the simulator loads."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PushSampling"]


@dataclass(frozen=True)
class PushSampling:
    """The push distribution and its randomisation (all lengths in metres).

    Attributes:
        region_low, region_high: ``(x, y)`` corners of the counter region where the
            object's centre of mass is placed.
        direction_range_deg: push directions (world yaw) are uniform within
            +/- this angle about ``+x``; the object's uniform yaw makes the push
            direction uniform in the object frame.
        height_margin: the lowest push height is ``pusher_radius + height_margin``.
        height_overshoot: the highest push height is this times the object's top
            height in its resting pose (pushes above the top miss).
        height_power: heights are ``lo + (hi - lo) * u**height_power``, ``u`` uniform,
            dense near the counter where sliding turns into toppling.
        lateral_overshoot: lateral offsets are uniform within this times the
            object's half-width across the push (offsets beyond it miss).
        clearance: start gap in front of the object's extent along the push.
        travel: push travel beyond the object's near extent.
        speed: nominal pusher speed (m/s) on a trapezoidal profile.
        acceleration: profile acceleration and deceleration (m/s^2).
        counter_friction, pusher_friction: uniform ranges of the friction
            coefficients object-counter and object-pusher.
        noise_height, noise_lateral: std of the execution noise (m).
        noise_direction_deg: std of the direction noise (degrees).
        noise_speed: relative speed noise, uniform in ``1 +/- noise_speed``.
        noop_radius, noop_height: the wide no-op proposal (App. E.4) starts the
            end effector uniformly within this planar radius of the object and up
            to this height.
        focus: fraction of pushes aimed at the middle of a face: the object's yaw
            is turned so that the push runs within ``focus_angle_deg`` of one of its
            principal horizontal axes (either sign), at a lateral offset within
            ``focus_offset`` times its half-width. Whether a push slides the object
            or slips off it turns on about a centimetre of offset and a few degrees
            of direction (planned slides live there); uniform pushes put about one
            in a thousand rows in that region.
        focus_angle_deg, focus_offset: the focused pushes' spread (see ``focus``).
    """

    region_low: tuple[float, float] = (0.62, -0.12)
    region_high: tuple[float, float] = (0.74, 0.12)
    direction_range_deg: float = 60.0
    height_margin: float = 0.002
    height_overshoot: float = 1.1
    height_power: float = 2.0
    lateral_overshoot: float = 1.2
    clearance: tuple[float, float] = (0.01, 0.03)
    travel: tuple[float, float] = (0.02, 0.35)
    speed: float = 0.15
    acceleration: float = 1.0
    counter_friction: tuple[float, float] = (0.3, 0.7)
    pusher_friction: tuple[float, float] = (0.2, 0.5)
    noise_height: float = 0.003
    noise_lateral: float = 0.003
    noise_direction_deg: float = 2.0
    noise_speed: float = 0.1
    noop_radius: float = 0.3
    noop_height: float = 0.3
    focus: float = 0.0
    focus_angle_deg: float = 10.0
    focus_offset: float = 0.3

    def __post_init__(self) -> None:
        for name in ("clearance", "travel", "counter_friction", "pusher_friction"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must be a range 0 <= low <= high, got {(lo, hi)}")
        if any(lo > hi for lo, hi in zip(self.region_low, self.region_high, strict=True)):
            raise ValueError("region_low must not exceed region_high")
        if self.speed <= 0 or self.acceleration <= 0:
            raise ValueError("speed and acceleration must be positive")
        if not 0 <= self.noise_speed < 1:
            raise ValueError("noise_speed must lie in [0, 1)")
        if not 0 <= self.focus <= 1:
            raise ValueError(f"focus must lie in [0, 1], got {self.focus}")
        if not (0 <= self.focus_angle_deg <= 90 and 0 <= self.focus_offset <= 1):
            raise ValueError("need 0 <= focus_angle_deg <= 90 and 0 <= focus_offset <= 1")

"""The names and the number of the skill-effect models' input features
(:mod:`skillplan.skills.model.features` computes them), without torch: a model's size
(:class:`~skillplan.skills.model.spec.ModelSpec`) is checked before it is built."""

from __future__ import annotations

__all__ = ["FEATURE_NAMES", "NUM_FEATURES"]

_POSE = ("x", "y", "z", "r00", "r01", "r10", "r11", "r20", "r21")
FEATURE_NAMES = (
    *("z", "up_x", "up_y", "up_z"),
    *(f"start_{k}" for k in _POSE),
    *(f"end_{k}" for k in _POSE),
    "clearance",
    *("offset_x", "offset_y", "offset_z", "lead", "length"),
)
"""Names of the features, in order (``up = R^T e_z``; ``rij``: 6D rotation entries)."""

NUM_FEATURES = len(FEATURE_NAMES)

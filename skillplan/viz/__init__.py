"""Rerun logging: the one module that knows Rerun entity paths and archetypes.

Conventions
-----------
* Every entity lives under ``world/``: a helper given ``path="belief"`` logs to
  ``world/belief`` (a path that already starts with ``world/`` is kept as is), and
  composite helpers add fixed children, e.g. ``world/belief/mean``.  The exact
  paths are listed in each helper's docstring and returned by it.
* Time is the ``step`` sequence timeline.  :class:`Recording` starts at
  ``step = 0`` so that everything logged (non-static) carries a ``step`` time;
  move it with :meth:`Recording.set_step` (thread-local, as in Rerun).  Helpers
  with ``per_step=True`` send one row per trajectory step ``0 .. T-1`` with
  ``send_columns`` and never touch the recording's current time.
  ``static=True`` logs timeless data (obstacles, goals, scene meshes) that shows
  on every step.
* 2-D data is lifted to 3-D with ``z = 0`` and logged with the 3-D archetypes, so
  the Dubins, ball, arm and push scenes share one 3-D view and one set of
  component names.  A 2-D ellipse is an ``Ellipsoids3D`` whose third half-size is
  0, drawn as a major wireframe: the ellipse outline plus its two principal axes.
  2-D disc obstacles become spheres centred in the ``z = 0`` plane (whose slice
  is the disc) and 2-D boxes become flat rectangles.
* Inputs are torch tensors, numpy arrays or nested sequences; each is checked
  for shape and finiteness and a bad one raises ``ValueError`` naming it.
* Colors are RGB or RGBA, integers in 0..255 or floats in [0, 1].
"""

from skillplan.viz._checks import ArrayLike as ArrayLike
from skillplan.viz._checks import Float as Float
from skillplan.viz.beliefs import log_belief, log_gaussian, log_sigma_points
from skillplan.viz.primitives import (
    log_arrows,
    log_box,
    log_path,
    log_points,
    log_scalar,
    log_spheres,
)
from skillplan.viz.recording import (
    STEP_TIMELINE,
    WORLD,
    Recording,
    entity_path,
    open_recording,
    set_step,
)
from skillplan.viz.recording import RecordingLike as RecordingLike
from skillplan.viz.transforms import log_mesh, log_transform

__all__ = [
    "STEP_TIMELINE",
    "WORLD",
    "Recording",
    "entity_path",
    "log_arrows",
    "log_belief",
    "log_box",
    "log_gaussian",
    "log_mesh",
    "log_path",
    "log_points",
    "log_scalar",
    "log_sigma_points",
    "log_spheres",
    "log_transform",
    "open_recording",
    "set_step",
]

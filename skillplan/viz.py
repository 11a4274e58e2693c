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

from __future__ import annotations

import operator
import os
import uuid
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TypeAlias

import numpy as np
import rerun as rr
import torch
from numpy.typing import NDArray

from skillplan._validation import check_finite, check_unit_quaternion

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

WORLD = "world"
STEP_TIMELINE = "step"

ArrayLike: TypeAlias = Any
"""A torch tensor, numpy array or nested sequence of numbers."""
Float: TypeAlias = NDArray[np.float64]


# --------------------------------------------------------------------------- recording


class Recording:
    """An ``.rrd`` recording written atomically; use it as a context manager.

    On entry a ``rr.RecordingStream`` starts streaming to a hidden temporary file
    next to ``path`` (same directory, so the final rename is atomic) and the
    ``step`` timeline is set to 0.  On a clean exit the stream is flushed and
    closed and the file renamed onto ``path``; if the block raises, the
    temporary file is deleted and a file already at ``path`` is left untouched.
    Nothing is written outside that directory and no viewer is spawned.

    Args:
        path: destination ``.rrd`` file; its directory must exist.
        application_id: the Rerun application id stored in the recording.
    """

    def __init__(self, path: str | os.PathLike[str], application_id: str = "skillplan") -> None:
        if not isinstance(application_id, str) or not application_id:
            raise ValueError(f"application_id must be a non-empty string, got {application_id!r}")
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"recording path {str(self.path)!r} is a directory")
        self.application_id = application_id
        self.step: int | None = None
        self._stream: rr.RecordingStream | None = None
        self._tmp: Path | None = None
        self._used = False

    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying ``rr.RecordingStream`` (only while the recording is open)."""
        if self._stream is None:
            state = "closed" if self._used else "not open"
            raise RuntimeError(
                f"recording {str(self.path)!r} is {state}; log inside `with open_recording(...)`"
            )
        return self._stream

    @property
    def is_open(self) -> bool:
        return self._stream is not None

    def set_step(self, t: int) -> None:
        """Set the ``step`` timeline for everything logged afterwards on this thread."""
        self.step = _check_int("step", t)
        self.stream.set_time(STEP_TIMELINE, sequence=self.step)

    def __enter__(self) -> Recording:
        if self._used:
            raise RuntimeError("a Recording can only be opened once")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"directory {str(self.path.parent)!r} does not exist")
        self._used = True
        stream = rr.RecordingStream(self.application_id, recording_id=uuid.uuid4())
        if not rr.is_enabled(stream):
            raise RuntimeError(
                f"Rerun logging is disabled (RERUN environment variable); cannot write {self.path}"
            )
        # Rerun creates the file itself (mode 0666 & ~umask, like any new file).
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex}.tmp")
        self._stream = stream
        try:
            stream.save(self._tmp)
            self.set_step(0)
        except BaseException:
            self._close(keep=False)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._close(keep=exc_type is None)

    def _close(self, *, keep: bool) -> None:
        stream, tmp = self._stream, self._tmp
        self._stream = None
        self._tmp = None
        try:
            if stream is not None:
                if keep:
                    stream.flush()
                # Closes the file sink, which writes the footer (chunk manifest).
                stream.disconnect()
            if keep:
                if tmp is None or not tmp.exists():
                    raise RuntimeError(f"Rerun wrote no data to {tmp}")
                with open(tmp, "rb") as f:
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
        finally:
            if tmp is not None and tmp.exists():
                tmp.unlink()

    def __repr__(self) -> str:
        state = "open" if self.is_open else ("closed" if self._used else "new")
        return f"Recording({str(self.path)!r}, {state})"


def open_recording(path: str | os.PathLike[str], application_id: str = "skillplan") -> Recording:
    """Return a :class:`Recording` that writes ``path`` atomically when its ``with`` exits.

    Example::

        with open_recording("run.rrd") as rec:
            log_spheres(rec, "obstacles", centers, radii, static=True)
            for t in range(T):
                rec.set_step(t)
                log_scalar(rec, "cost", cost[t])
    """
    return Recording(path, application_id)


RecordingLike: TypeAlias = Recording | rr.RecordingStream


def _stream(rec: RecordingLike) -> rr.RecordingStream:
    if isinstance(rec, Recording):
        return rec.stream
    if isinstance(rec, rr.RecordingStream):
        return rec
    raise ValueError(f"rec must be a Recording or rerun.RecordingStream, got {type(rec).__name__}")


def set_step(rec: RecordingLike, t: int) -> None:
    """Set the ``step`` timeline on ``rec`` (a :class:`Recording` or a raw stream)."""
    if isinstance(rec, Recording):
        rec.set_step(t)
    else:
        _stream(rec).set_time(STEP_TIMELINE, sequence=_check_int("step", t))


def entity_path(path: str) -> str:
    """Map a helper's ``path`` to its Rerun entity path under ``world/``.

    ``"belief"`` and ``"/belief/"`` give ``"world/belief"``; ``"world/belief"`` is
    kept.  Empty paths and empty segments (``"a//b"``) raise ``ValueError``.
    """
    if not isinstance(path, str):
        raise ValueError(f"path must be a string, got {type(path).__name__}")
    stripped = path.strip().strip("/")
    if not stripped:
        raise ValueError("path must be a non-empty entity path")
    parts = stripped.split("/")
    if any(not p.strip() for p in parts):
        raise ValueError(f"path {path!r} has an empty segment")
    if parts[0] != WORLD:
        parts.insert(0, WORLD)
    return "/".join(parts)


# --------------------------------------------------------------------------- validation


def _check_int(name: str, value: Any) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None


def _tensor(name: str, value: ArrayLike) -> torch.Tensor:
    """``value`` as a finite float64 CPU tensor (gradients detached)."""
    try:
        if torch.is_tensor(value):
            t = value.detach().cpu()
        else:
            t = torch.as_tensor(np.asarray(value))
        if t.is_complex() or not (t.is_floating_point() or t.dtype == torch.bool or _is_int(t)):
            raise TypeError
        t = t.to(torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(
            f"{name} must be a real numeric tensor or array, got {type(value).__name__}"
        ) from None
    return check_finite(name, t)


def _is_int(t: torch.Tensor) -> bool:
    return not t.is_floating_point() and not t.is_complex() and t.dtype != torch.bool


def _shape_error(name: str, expected: str, t: torch.Tensor) -> ValueError:
    return ValueError(f"{name} must have shape {expected} with d in (2, 3), got {tuple(t.shape)}")


def _points(name: str, value: ArrayLike, expected: str, ndim: int) -> torch.Tensor:
    """Tensor of shape ``[..., d]`` with ``ndim`` dims and ``d`` in (2, 3)."""
    t = _tensor(name, value)
    if t.dim() != ndim or t.shape[-1] not in (2, 3):
        raise _shape_error(name, expected, t)
    return t


def _lift(t: torch.Tensor) -> Float:
    """``[..., 2]`` or ``[..., 3]`` -> numpy ``[..., 3]`` with ``z = 0`` for 2-D."""
    a = t.numpy()
    if a.shape[-1] == 2:
        a = np.concatenate([a, np.zeros((*a.shape[:-1], 1))], axis=-1)
    return a


def _positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _radii(name: str, value: ArrayLike | None, n: int) -> NDArray[np.float32] | None:
    """``None``, a scalar or ``[n]`` strictly positive radii -> float32 ``[1]`` or ``[n]``."""
    if value is None:
        return None
    t = _tensor(name, value)
    if t.dim() == 0:
        t = t.reshape(1)
    if t.dim() != 1 or t.shape[0] not in (1, n):
        raise ValueError(f"{name} must be a scalar or have shape [{n}], got {tuple(t.shape)}")
    if bool((t <= 0).any()):
        raise ValueError(f"{name} must be positive")
    return t.numpy().astype(np.float32)


def _colors(name: str, value: ArrayLike | None, n: int = 1) -> NDArray[np.uint8] | None:
    """``None``, one color ``[3|4]`` or ``n`` colors ``[n, 3|4]`` -> uint8 RGBA ``[1|n, 4]``."""
    if value is None:
        return None
    raw = value.detach().cpu() if torch.is_tensor(value) else np.asarray(value)
    is_int = _is_int(raw) if torch.is_tensor(raw) else np.issubdtype(raw.dtype, np.integer)
    t = _tensor(name, raw)
    shape = tuple(t.shape)
    if t.dim() == 1:
        t = t.reshape(1, -1)
    if t.dim() != 2 or t.shape[-1] not in (3, 4) or t.shape[0] not in (1, n):
        expected = "[3] or [4]" if n == 1 else f"[3], [4], [{n}, 3] or [{n}, 4]"
        raise ValueError(f"{name} must have shape {expected}, got {shape}")
    if is_int:
        if bool(((t < 0) | (t > 255)).any()):
            raise ValueError(f"{name} holds integers, which must lie in 0..255")
    else:
        if bool(((t < 0) | (t > 1)).any()):
            raise ValueError(f"{name} holds floats, which must lie in [0, 1]")
        t = torch.round(t * 255)
    rgba = t.numpy().astype(np.uint8)
    if rgba.shape[-1] == 3:
        rgba = np.concatenate([rgba, np.full((rgba.shape[0], 1), 255, np.uint8)], axis=-1)
    return rgba


def _psd(name: str, cov: torch.Tensor) -> torch.Tensor:
    """Require symmetric positive *semi*-definite ``[..., d, d]`` (degenerate is drawn flat)."""
    scale = cov.abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1e-300)
    tol = 1e-6
    if not bool(((cov - cov.mT).abs() <= tol * scale).all()):
        raise ValueError(f"{name} is not symmetric")
    evals = torch.linalg.eigvalsh(0.5 * (cov + cov.mT))
    if bool((evals < -tol * scale[..., 0]).any()):
        raise ValueError(f"{name} is not positive semi-definite")
    return cov


def _sigmas(name: str, value: float | Sequence[float]) -> list[float]:
    values = [value] if isinstance(value, int | float) else list(value)
    if not values:
        raise ValueError(f"{name} must hold at least one value")
    return [_positive(name, v) for v in values]


# --------------------------------------------------------------------------- geometry


def _rotation_to_quaternion(rot: Float) -> Float:
    """Rotation matrices ``[N, 3, 3]`` -> unit quaternions ``[N, 4]`` (x, y, z, w).

    Shepperd's method: build the quaternion from whichever of ``w, x, y, z`` has
    the largest magnitude, which keeps it well conditioned for every rotation.
    """
    m = rot
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s10, s02, s21 = m[:, 1, 0] + m[:, 0, 1], m[:, 0, 2] + m[:, 2, 0], m[:, 2, 1] + m[:, 1, 2]
    t = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1,
    )
    # Row k: (w, x, y, z) scaled by 4 * (w, x, y, z)[k].
    cand = np.stack(
        [
            np.stack([t[:, 0], d21, d02, d10], -1),
            np.stack([d21, t[:, 1], s10, s02], -1),
            np.stack([d02, s10, t[:, 2], s21], -1),
            np.stack([d10, s02, s21, t[:, 3]], -1),
        ],
        axis=1,
    )
    q = cand[np.arange(len(m)), t.argmax(-1)]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q[:, [1, 2, 3, 0]]


def _ellipsoids(
    means: torch.Tensor, covs: torch.Tensor, sigmas: Sequence[float]
) -> tuple[Float, Float, Float]:
    """Centers, half-sizes and quaternions ``[N * S, 3|3|4]`` of sigma-ellipsoids.

    Instance order is mean-major: all ``sigmas`` of mean 0, then mean 1, ...
    For ``d = 2`` the third half-size is 0 (a flat ellipse in the ``z = 0`` plane).
    """
    n, d = means.shape
    evals, evecs = torch.linalg.eigh(0.5 * (covs + covs.mT))
    # A proper rotation: flip the last eigenvector where det = -1.
    flip = torch.linalg.det(evecs) < 0
    evecs[flip, :, -1] *= -1
    rot = np.tile(np.eye(3), (n, 1, 1))
    rot[:, :d, :d] = evecs.numpy()
    std = np.zeros((n, 3))
    std[:, :d] = evals.clamp_min(0).sqrt().numpy()
    quats = _rotation_to_quaternion(rot)
    s = np.asarray(sigmas, dtype=np.float64)
    half = (std[:, None, :] * s[None, :, None]).reshape(-1, 3)
    centers = np.repeat(_lift(means), len(s), axis=0)
    return centers, half, np.repeat(quats, len(s), axis=0)


def _time_column(n: int) -> rr.TimeColumn:
    return rr.TimeColumn(STEP_TIMELINE, sequence=np.arange(n, dtype=np.int64))


def _repeat(color: NDArray[np.uint8] | None, n: int) -> NDArray[np.uint8] | None:
    return None if color is None else np.repeat(color[:1], n, axis=0)


# --------------------------------------------------------------------------- helpers


def log_belief(
    rec: RecordingLike,
    path: str,
    means: ArrayLike,
    covariances: ArrayLike,
    *,
    sigma: float = 2.0,
    color: ArrayLike | None = None,
    per_step: bool = False,
    static: bool = False,
) -> str:
    """Log a Gaussian belief trajectory: the mean path and sigma-ellipses.

    Entities (``E = world/<path>``):

    * ``E/mean`` - ``LineStrips3D``, one strip through the ``T`` means;
    * ``E/ellipses`` - ``Ellipsoids3D``, ``T`` instances with half-sizes
      ``sigma * sqrt(eigvals)`` along the covariance eigenvectors (flat for d = 2);
    * with ``per_step``: ``E/per_step/mean`` (``Points3D``) and
      ``E/per_step/ellipse`` (``Ellipsoids3D``), one instance per row on the
      ``step`` timeline at ``step = 0 .. T-1``.

    Args:
        means: ``[T, d]`` with ``d`` in (2, 3).
        covariances: ``[T, d, d]`` symmetric positive semi-definite.
        sigma: ellipse scale in standard deviations.
        color: one RGB(A) color for the whole belief.
        per_step: also log each step's mean and ellipse on the ``step`` timeline.
        static: log the whole-trajectory entities as static.

    Returns:
        The entity path ``E``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    mu = _points("means", means, "[T, d]", 2)
    t_len, d = mu.shape
    cov = _tensor("covariances", covariances)
    if tuple(cov.shape) != (t_len, d, d):
        raise ValueError(
            f"covariances must have shape [T, d, d] = {[t_len, d, d]} to match means, "
            f"got {tuple(cov.shape)}"
        )
    _psd("covariances", cov)
    s = _positive("sigma", sigma)
    rgba = _colors("color", color)
    centers, half, quats = _ellipsoids(mu, cov, [s])
    stream.log(
        f"{root}/mean", rr.LineStrips3D([_lift(mu)], colors=rgba), static=static, strict=True
    )
    stream.log(
        f"{root}/ellipses",
        rr.Ellipsoids3D(
            centers=centers,
            half_sizes=half,
            quaternions=quats,
            colors=rgba,
            fill_mode="MajorWireframe",
        ),
        static=static,
        strict=True,
    )
    if per_step:
        stream.send_columns(
            f"{root}/per_step/mean",
            indexes=[_time_column(t_len)],
            columns=rr.Points3D.columns(positions=_lift(mu), colors=_repeat(rgba, t_len)),
            strict=True,
        )
        stream.send_columns(
            f"{root}/per_step/ellipse",
            indexes=[_time_column(t_len)],
            columns=rr.Ellipsoids3D.columns(
                centers=centers,
                half_sizes=half,
                quaternions=quats,
                colors=_repeat(rgba, t_len),
                fill_mode=["MajorWireframe"] * t_len,
            ),
            strict=True,
        )
    return root


def log_sigma_points(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    *,
    color: ArrayLike | None = None,
    radii: ArrayLike | None = None,
    per_step: bool = False,
    static: bool = False,
) -> str:
    """Log sigma points ``[T, P, d]`` as one ``Points3D`` of ``T * P`` instances at ``E``.

    With ``per_step`` also ``E/per_step``: ``Points3D`` with ``P`` points per row on
    the ``step`` timeline at ``step = 0 .. T-1``.  ``radii`` is a scalar.
    Returns ``E = world/<path>``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    pts = _points("points", points, "[T, P, d]", 3)
    t_len, p_len, _ = pts.shape
    flat = _lift(pts.reshape(t_len * p_len, -1))
    rgba = _colors("color", color)
    r = _radii("radii", radii, 1)
    stream.log(root, rr.Points3D(flat, colors=rgba, radii=r), static=static, strict=True)
    if per_step:
        stream.send_columns(
            f"{root}/per_step",
            indexes=[_time_column(t_len)],
            columns=rr.Points3D.columns(
                positions=flat,
                colors=_repeat(rgba, t_len * p_len),
                radii=None if r is None else np.repeat(r, t_len * p_len),
            ).partition([p_len] * t_len),
            strict=True,
        )
    return root


def log_path(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    color: ArrayLike | None = None,
    *,
    radii: float | None = None,
    static: bool = False,
) -> str:
    """Log a path ``[T, d]`` (one strip) or rollouts ``[N, T, d]`` (``N`` strips).

    Logs a ``LineStrips3D`` at ``E = world/<path>`` and returns ``E``; ``radii`` is the
    line radius.
    """
    stream = _stream(rec)
    root = entity_path(path)
    pts = _tensor("points", points)
    if pts.dim() == 2:
        pts = pts.unsqueeze(0)
    if pts.dim() != 3 or pts.shape[-1] not in (2, 3):
        raise _shape_error("points", "[T, d] or [N, T, d]", pts)
    stream.log(
        root,
        rr.LineStrips3D(
            list(_lift(pts)), colors=_colors("color", color), radii=_radii("radii", radii, 1)
        ),
        static=static,
        strict=True,
    )
    return root


def log_points(
    rec: RecordingLike,
    path: str,
    points: ArrayLike,
    colors: ArrayLike | None = None,
    radii: ArrayLike | None = None,
    *,
    static: bool = False,
) -> str:
    """Log ``points [N, d]`` as ``Points3D`` at ``E = world/<path>``; returns ``E``.

    ``colors`` is one color or ``[N, 3|4]``; ``radii`` a scalar or ``[N]``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    pts = _points("points", points, "[N, d]", 2)
    n = pts.shape[0]
    stream.log(
        root,
        rr.Points3D(
            _lift(pts), colors=_colors("colors", colors, n), radii=_radii("radii", radii, n)
        ),
        static=static,
        strict=True,
    )
    return root


def log_spheres(
    rec: RecordingLike,
    path: str,
    centers: ArrayLike,
    radii: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log spherical obstacles as solid ``Ellipsoids3D`` (``N`` instances) at ``E``.

    Args:
        centers: ``[N, d]``; 2-D discs become spheres centred in the ``z = 0`` plane.
        radii: ``[N]`` or a scalar shared by all.

    Returns ``E = world/<path>``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    c = _points("centers", centers, "[N, d]", 2)
    n = c.shape[0]
    r = _radii("radii", radii, n)
    assert r is not None
    half = np.repeat(np.broadcast_to(r, (n,))[:, None], 3, axis=1)
    stream.log(
        root,
        rr.Ellipsoids3D(
            centers=_lift(c), half_sizes=half, colors=_colors("color", color), fill_mode="Solid"
        ),
        static=static,
        strict=True,
    )
    return root


def log_box(
    rec: RecordingLike,
    path: str,
    low: ArrayLike,
    high: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log axis-aligned boxes (goal regions) ``[low, high]`` as ``Boxes3D`` at ``E``.

    ``low`` and ``high`` are ``[d]`` (one box) or ``[K, d]`` (``K`` boxes) with
    ``low <= high``; 2-D boxes are flat rectangles at ``z = 0``.
    Returns ``E = world/<path>``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    lo = _tensor("low", low)
    hi = _tensor("high", high)
    if lo.dim() not in (1, 2) or lo.shape[-1] not in (2, 3):
        raise _shape_error("low", "[d] or [K, d]", lo)
    if hi.shape != lo.shape:
        raise ValueError(
            f"high must have the same shape as low {tuple(lo.shape)}, got {tuple(hi.shape)}"
        )
    lo, hi = lo.reshape(-1, lo.shape[-1]), hi.reshape(-1, lo.shape[-1])
    if bool((hi < lo).any()):
        raise ValueError("box bounds must satisfy low <= high")
    mins = _lift(lo)
    stream.log(
        root,
        rr.Boxes3D(mins=mins, sizes=_lift(hi) - mins, colors=_colors("color", color)),
        static=static,
        strict=True,
    )
    return root


def log_gaussian(
    rec: RecordingLike,
    path: str,
    mean: ArrayLike,
    cov: ArrayLike,
    sigmas: float | Sequence[float] = (1.0, 2.0),
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log Gaussian goal ellipses: one ``Ellipsoids3D`` instance per component and sigma.

    Args:
        mean: ``[d]`` or ``[K, d]`` (e.g. GMM components).
        cov: ``[d, d]`` or ``[K, d, d]``, symmetric positive semi-definite.
        sigmas: the ellipse scales, in standard deviations.

    Logs ``K * len(sigmas)`` instances at ``E = world/<path>``, ordered
    component-major, and returns ``E``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    mu = _tensor("mean", mean)
    if mu.dim() not in (1, 2) or mu.shape[-1] not in (2, 3):
        raise _shape_error("mean", "[d] or [K, d]", mu)
    d = mu.shape[-1]
    c = _tensor("cov", cov)
    if c.shape != (*mu.shape, d):
        raise ValueError(
            f"cov must have shape {[*mu.shape, d]} to match mean, got {tuple(c.shape)}"
        )
    mu, c = mu.reshape(-1, d), c.reshape(-1, d, d)
    _psd("cov", c)
    centers, half, quats = _ellipsoids(mu, c, _sigmas("sigmas", sigmas))
    stream.log(
        root,
        rr.Ellipsoids3D(
            centers=centers,
            half_sizes=half,
            quaternions=quats,
            colors=_colors("color", color),
            fill_mode="MajorWireframe",
        ),
        static=static,
        strict=True,
    )
    return root


def log_arrows(
    rec: RecordingLike,
    path: str,
    origins: ArrayLike,
    vectors: ArrayLike,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log arrows (e.g. pushes) ``origins [N, d] -> origins + vectors`` as ``Arrows3D``.

    Returns ``E = world/<path>``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    o = _points("origins", origins, "[N, d]", 2)
    v = _tensor("vectors", vectors)
    if v.shape != o.shape:
        raise ValueError(
            f"vectors must have the same shape as origins {tuple(o.shape)}, got {tuple(v.shape)}"
        )
    stream.log(
        root,
        rr.Arrows3D(origins=_lift(o), vectors=_lift(v), colors=_colors("color", color)),
        static=static,
        strict=True,
    )
    return root


def _transform(translation: ArrayLike, quaternion: ArrayLike) -> tuple[Float, Float]:
    tr = _tensor("translation", translation)
    if tuple(tr.shape) != (3,):
        raise ValueError(f"translation must have shape [3], got {tuple(tr.shape)}")
    q = _tensor("quaternion", quaternion)
    if tuple(q.shape) != (4,):
        raise ValueError(f"quaternion must have shape [4] (x, y, z, w), got {tuple(q.shape)}")
    check_unit_quaternion("quaternion", q)
    return tr.numpy(), (q / q.norm()).numpy()


def log_transform(
    rec: RecordingLike,
    path: str,
    translation: ArrayLike,
    quaternion: ArrayLike,
    *,
    static: bool = False,
) -> str:
    """Log a pose ``translation [3]``, unit ``quaternion [4]`` (x, y, z, w) as ``Transform3D``.

    The pose maps the entity's frame into its parent's, so it moves everything
    logged at ``E = world/<path>`` and below (e.g. a robot link whose mesh was
    logged once, statically).  Returns ``E``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    tr, q = _transform(translation, quaternion)
    stream.log(
        root,
        rr.Transform3D(translation=tr, quaternion=rr.Quaternion(xyzw=q)),
        static=static,
        strict=True,
    )
    return root


def log_mesh(
    rec: RecordingLike,
    path: str,
    vertices: ArrayLike,
    faces: ArrayLike,
    transform: tuple[ArrayLike, ArrayLike] | None = None,
    *,
    color: ArrayLike | None = None,
    static: bool = False,
) -> str:
    """Log a triangle mesh as ``Mesh3D`` at ``E = world/<path>``.

    Args:
        vertices: ``[V, 3]``.
        faces: ``[F, 3]`` integer vertex indices in ``0 .. V-1``.
        transform: optional ``(translation [3], quaternion [4] xyzw)``, logged as a
            ``Transform3D`` on the same entity (see :func:`log_transform`).
        color: one RGB(A) albedo color.

    Returns ``E``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    verts = _tensor("vertices", vertices)
    if verts.dim() != 2 or verts.shape[-1] != 3:
        raise ValueError(f"vertices must have shape [V, 3], got {tuple(verts.shape)}")
    f = _tensor("faces", faces)
    if f.dim() != 2 or f.shape[-1] != 3:
        raise ValueError(f"faces must have shape [F, 3], got {tuple(f.shape)}")
    if bool((f != f.round()).any()):
        raise ValueError("faces must hold integer vertex indices")
    if bool(((f < 0) | (f >= verts.shape[0])).any()):
        raise ValueError(f"faces must index vertices in 0..{verts.shape[0] - 1}")
    rgba = _colors("color", color)
    parts: list[Any] = [
        rr.Mesh3D(
            vertex_positions=verts.numpy(),
            triangle_indices=f.numpy().astype(np.uint32),
            albedo_factor=None if rgba is None else rgba[0],
        )
    ]
    if transform is not None:
        if not isinstance(transform, tuple | list) or len(transform) != 2:
            raise ValueError("transform must be a (translation [3], quaternion [4]) pair")
        tr, q = _transform(*transform)
        parts.append(rr.Transform3D(translation=tr, quaternion=rr.Quaternion(xyzw=q)))
    stream.log(root, *parts, static=static, strict=True)
    return root


def log_scalar(rec: RecordingLike, path: str, value: float | ArrayLike) -> str:
    """Log one finite number (a 0-d or 1-element tensor is fine) as ``Scalars`` at ``E``.

    It is logged at the recording's current ``step``; returns ``E = world/<path>``.
    """
    stream = _stream(rec)
    root = entity_path(path)
    v = _tensor("value", value)
    if v.numel() != 1:
        raise ValueError(f"value must be a single number, got shape {tuple(v.shape)}")
    stream.log(root, rr.Scalars(float(v.reshape(()))), strict=True)
    return root

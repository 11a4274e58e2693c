"""Logging of poses (``Transform3D``) and triangle meshes."""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from skillplan._validation import check_unit_quaternion
from skillplan.viz._checks import ArrayLike, Float, as_colors, as_tensor
from skillplan.viz.recording import RecordingLike, entity_path, stream_of


def _transform(translation: ArrayLike, quaternion: ArrayLike) -> tuple[Float, Float]:
    tr = as_tensor("translation", translation)
    if tuple(tr.shape) != (3,):
        raise ValueError(f"translation must have shape [3], got {tuple(tr.shape)}")
    q = as_tensor("quaternion", quaternion)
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
    stream = stream_of(rec)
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
    stream = stream_of(rec)
    root = entity_path(path)
    verts = as_tensor("vertices", vertices)
    if verts.dim() != 2 or verts.shape[-1] != 3:
        raise ValueError(f"vertices must have shape [V, 3], got {tuple(verts.shape)}")
    f = as_tensor("faces", faces)
    if f.dim() != 2 or f.shape[-1] != 3:
        raise ValueError(f"faces must have shape [F, 3], got {tuple(f.shape)}")
    if bool((f != f.round()).any()):
        raise ValueError("faces must hold integer vertex indices")
    if bool(((f < 0) | (f >= verts.shape[0])).any()):
        raise ValueError(f"faces must index vertices in 0..{verts.shape[0] - 1}")
    rgba = as_colors("color", color)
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

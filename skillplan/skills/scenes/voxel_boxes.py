"""A triangle mesh's solid as a few axis-aligned boxes, for the planner's penetration costs.

The planner's scene costs (:mod:`skillplan.skills.plan.costs`) measure depths in
axis-aligned boxes. Furniture given as a mesh is turned into boxes once, at load:

1. a voxel grid of pitch ``p`` whose voxel *centres* lie at ``bounds.min + k p``
   (so a face at a whole number of pitches from the mesh's lower corner passes
   through voxel centres, half a pitch from the voxels' faces);
2. every voxel that touches a triangle (the exact separating-axis test of
   Akenine-Moller, "Fast 3D triangle-box overlap testing", 2001) is solid, and
   so is every voxel that those enclose (``scipy.ndimage.binary_fill_holes``):
   a mesh with holes narrower than a voxel (not watertight) is filled as well;
3. the solid voxels are covered greedily by boxes, each grown from the first
   voxel not yet covered along the three axes through solid voxels (boxes may
   overlap; the growth order of the axes that gives the fewest boxes is kept).

The boxes cover the solid: a point inside the mesh lies in a voxel that touches
the surface or is enclosed by such voxels. A point of a box lies at most one
voxel diagonal (``sqrt(3) p``) from the mesh's surface, or inside it; a face of
the mesh at a whole number of pitches from its lower corner is reproduced half a
pitch proud.
"""

from __future__ import annotations

import itertools

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy import ndimage

from skillplan.skills.scenes.boxes import Box

__all__ = ["box_decomposition", "solid_voxels", "triangle_box_overlap", "voxel_count"]

_SLACK = 1e-6
"""Voxels within this fraction of a pitch of a triangle are candidates too (rounding)."""

_TOUCH = 1.0 + 1e-6
"""Candidates are tested this much larger, so a face on a voxel boundary marks both sides."""

_CHUNK = 500_000
"""Voxel columns laid out at once (each tested at up to 5 voxels: tens of MB of float64)."""


def triangle_box_overlap(
    triangles: NDArray[np.float64], centers: NDArray[np.float64], half: float
) -> NDArray[np.bool_]:
    """Whether each triangle ``[N, 3, 3]`` touches the cube ``centers [N, 3] +/- half``, ``[N]``.

    The separating-axis test over the cube's 3 face normals, the triangle's normal
    and the 9 cross products of the cube's axes with the triangle's edges; touching
    counts as overlapping.
    """
    v = np.ascontiguousarray(np.moveaxis(triangles - centers[:, None, :], 0, 2))  # [3, 3, N]
    apart = (v.min(0) > half).any(0) | (v.max(0) < -half).any(0)  # the cube's normals
    for i in range(3):
        e = v[(i + 1) % 3] - v[i]  # [3, N] an edge
        for a, b in ((1, 2), (2, 0), (0, 1)):  # axis x, y, z crossed with the edge
            # the projection of vertex k on (unit_c x e) is e_a v_kb - e_b v_ka (c, a, b cyclic)
            p = e[a] * v[:, b] - e[b] * v[:, a]  # [3 vertices, N]
            radius = half * (np.abs(e[a]) + np.abs(e[b]))
            apart |= (p.min(0) > radius) | (p.max(0) < -radius)
    e0, e1 = v[1] - v[0], v[2] - v[1]
    normal = np.stack(
        [
            e0[1] * e1[2] - e0[2] * e1[1],
            e0[2] * e1[0] - e0[0] * e1[2],
            e0[0] * e1[1] - e0[1] * e1[0],
        ]
    )
    offset = (normal * v[0]).sum(0)
    apart |= np.abs(offset) > half * np.abs(normal).sum(0)
    return ~apart


def _grid(mesh: trimesh.Trimesh, pitch: float) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Lower corner ``[3]`` of voxel 0 and the grid's shape ``[3]`` (one empty voxel of margin)."""
    origin = np.asarray(mesh.bounds[0], dtype=np.float64) - 1.5 * pitch
    return origin, np.floor((mesh.bounds[1] - origin) / pitch).astype(np.int64) + 2


def voxel_count(mesh: trimesh.Trimesh, pitch: float) -> int:
    """Voxels of the grid :func:`solid_voxels` builds for ``mesh`` at ``pitch``."""
    return int(np.prod(_grid(mesh, pitch)[1]))


def solid_voxels(
    mesh: trimesh.Trimesh, pitch: float
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Steps 1-2 of the module docstring: ``(solid [X, Y, Z], lower corner of voxel 0 [3])``.

    The grid has one empty voxel of margin on every side. The voxels tested for a
    triangle are those of the columns along its normal's dominant axis that its
    plane meets (at most four per column, five where it touches a boundary), not
    all of its bounding box.
    """
    tri = np.asarray(mesh.triangles, dtype=np.float64)  # [F, 3, 3]
    origin, shape = _grid(mesh, pitch)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # [F, 3]
    keep = np.linalg.norm(normal, axis=-1) > 1e-12 * max(float(mesh.scale), 1.0) ** 2
    tri, normal = tri[keep], normal[keep]  # zero-area faces add no surface
    axis = np.abs(normal).argmax(-1)  # [F] the dominant axis: one voxel column per (u, v)
    lo = np.floor((tri.min(1) - origin) / pitch - _SLACK).astype(np.int64)  # [F, 3]
    hi = np.floor((tri.max(1) - origin) / pitch + _SLACK).astype(np.int64)
    surface = np.zeros(tuple(shape), dtype=bool)
    for d in range(3):
        pick = axis == d
        u, v = [a for a in range(3) if a != d]
        columns = (hi[pick][:, [u, v]] - lo[pick][:, [u, v]] + 1).prod(-1)  # [F_d]
        for a, b in _chunks(columns):
            face = np.flatnonzero(pick)[np.repeat(np.arange(a, b), columns[a:b])]
            first = np.concatenate([[0], np.cumsum(columns[a:b])])[:-1]
            rank = np.arange(len(face)) - np.repeat(first, columns[a:b])
            width = hi[face, v] - lo[face, v] + 1
            col = np.zeros((len(face), 3), dtype=np.int64)
            col[:, u] = lo[face, u] + rank // width
            col[:, v] = lo[face, v] + rank % width
            layers = _plane_layers(tri[face], normal[face], col, origin, pitch, d, (u, v))
            k0 = np.maximum(layers[0], lo[face, d])
            k1 = np.minimum(layers[1], hi[face, d])
            for step in range(5):  # the plane meets at most 4 voxels of a column (+1: touching)
                idx = col.copy()
                idx[:, d] = k0 + step
                ok = idx[:, d] <= k1
                centers = origin + (idx[ok] + 0.5) * pitch
                hit = triangle_box_overlap(tri[face[ok]], centers, _TOUCH * pitch / 2)
                surface[tuple(idx[ok][hit].T)] = True
    return ndimage.binary_fill_holes(surface), origin


def _plane_layers(
    tri: NDArray[np.float64],
    normal: NDArray[np.float64],
    col: NDArray[np.int64],
    origin: NDArray[np.float64],
    pitch: float,
    d: int,
    uv: tuple[int, int],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """First and last voxel index ``[C]`` along axis ``d`` that each triangle's plane
    meets within its column ``col [C, 3]`` (the closed square of the column)."""
    u, v = uv
    offset = np.einsum("ci,ci->c", normal, tri[:, 0])
    corners = []
    for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
        cu = origin[u] + (col[:, u] + du) * pitch
        cv = origin[v] + (col[:, v] + dv) * pitch
        corners.append((offset - normal[:, u] * cu - normal[:, v] * cv) / normal[:, d])
    w = np.stack(corners, -1)  # [C, 4] the plane's height over the corners
    first = np.floor((w.min(-1) - origin[d]) / pitch - _SLACK).astype(np.int64)
    last = np.floor((w.max(-1) - origin[d]) / pitch + _SLACK).astype(np.int64)
    return first, last


def _chunks(total: NDArray[np.int64]) -> list[tuple[int, int]]:
    """Ranges of triangles with about :data:`_CHUNK` candidates each (one triangle at least)."""
    out, a, size = [], 0, 0
    for i, n in enumerate(total.tolist()):
        size += n
        if size >= _CHUNK:
            out.append((a, i + 1))
            a, size = i + 1, 0
    if a < len(total):
        out.append((a, len(total)))
    return out


def _cover(solid: NDArray[np.bool_], order: tuple[int, ...]) -> list[tuple[NDArray, NDArray]]:
    """Step 3 for one growth order of the axes: ``[(lower index [3], upper index [3]), ...]``."""
    todo = solid.copy()
    flat = todo.reshape(-1)  # a view: clearing a box in ``todo`` clears it here
    out: list[tuple[NDArray, NDArray]] = []
    pos = 0
    while True:
        pos += int(np.argmax(flat[pos:]))  # the next voxel not yet covered (scan order)
        if not flat[pos]:
            return out
        start = np.array(np.unravel_index(pos, solid.shape))
        stop = start + 1
        for axis in order:
            while stop[axis] < solid.shape[axis]:
                probe = [slice(int(a), int(b)) for a, b in zip(start, stop, strict=True)]
                probe[axis] = slice(int(stop[axis]), int(stop[axis]) + 1)
                if not solid[tuple(probe)].all():
                    break
                stop[axis] += 1
        todo[tuple(slice(int(a), int(b)) for a, b in zip(start, stop, strict=True))] = False
        out.append((start, stop))


def box_decomposition(mesh: trimesh.Trimesh, pitch: float, name: str = "part") -> list[Box]:
    """Boxes covering the solid of ``mesh`` (world coordinates) at voxel ``pitch`` (m).

    Returns the fewest boxes over the six growth orders (module docstring), named
    ``{name}{i}``.
    """
    solid, origin = solid_voxels(mesh, pitch)
    best = min(
        (_cover(solid, order) for order in itertools.permutations(range(3))),
        key=len,
    )
    return [
        Box.from_bounds(f"{name}{i}", origin + lo * pitch, origin + hi * pitch)
        for i, (lo, hi) in enumerate(best)
    ]

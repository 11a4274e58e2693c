"""The tool that wrote the shipped bottle mesh (``data/objects/bottle.obj``), with manifold3d.

A cleaner-bottle-like solid (the paper's YCB cleaner bottle, Sec. 8.5, App. E.1):
a body with a stadium cross-section (flat front and back faces, fully rounded
narrow ends, so it cannot rest on a narrow side), a shoulder, a neck and a
sprayer head (slanted top, nozzle and trigger). Nothing at run time calls this:
collect, train, goals, solve and execution load the shipped file, whose content
is the object's identity. A new manifold3d release may triangulate the union
differently (4.0 gives 163 vertices where 3.5 gave 173, same volume, area and
centre of mass), which is why the mesh is data and this is only a tool.

Usage (needs the ``generate`` extra: ``pip install -e ".[generate]"``)::

    python -m skillplan.skills.objects.bottle_mesh OUT.obj
"""

from __future__ import annotations

import sys
from importlib.metadata import version
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh

from skillplan.skills.objects.bottle import BottleSpec
from skillplan.skills.objects.files import write_exact_obj

__all__ = ["make_bottle_mesh", "write_bottle_mesh"]


def _stadium(spec: BottleSpec) -> mf.CrossSection:
    """Body cross-section: a stadium (width along x, depth along y) with mold seams.

    The semicircular ends alone would leave polygon facets on the narrow sides on
    which the bottle balances (an artifact of faceting a curve whose top is an
    unstable equilibrium); a seam ridge ``seam`` proud of the arcs at each end
    tilts those facets enough that the bottle rolls off them onto a flat side.
    """
    r = spec.depth / 2
    offset = spec.width / 2 - r - spec.seam
    ring = np.asarray(mf.CrossSection.circle(r, spec.segments).to_polygons()[0], dtype=np.float64)
    pts = [ring + np.array([s * offset, 0.0]) for s in (-1, 1)]
    pts.append(np.array([[-spec.width / 2, 0.0], [spec.width / 2, 0.0]]))
    return mf.CrossSection.hull_points(np.vstack(pts))


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> mf.Manifold:
    size = tuple(h - l for l, h in zip(lo, hi, strict=True))
    return mf.Manifold.cube(size).translate(lo)


def make_bottle_mesh(spec: BottleSpec | None = None) -> trimesh.Trimesh:
    """Build the watertight bottle mesh in the object frame (deterministic).

    Args:
        spec: dimensions; defaults to :class:`BottleSpec`.

    Returns:
        A watertight, single-body ``trimesh.Trimesh`` (metres).
    """
    s = spec or BottleSpec()
    section = _stadium(s)
    body = mf.Manifold.extrude(section, s.body_height)
    shoulder_top = s.body_height + s.shoulder_height
    shoulder = mf.Manifold.batch_hull(
        [
            mf.Manifold.extrude(section, 1e-3).translate((0.0, 0.0, s.body_height - 1e-3)),
            mf.Manifold.cylinder(1e-3, s.neck_radius, -1.0, s.segments).translate(
                (0.0, 0.0, shoulder_top)
            ),
        ]
    )
    neck = mf.Manifold.cylinder(s.neck_top - s.body_height, s.neck_radius, -1.0, s.segments)
    neck = neck.translate((0.0, 0.0, s.body_height))
    hd = s.head_half_depth
    corners = [
        (x, y, z)
        for x, top in ((s.head_back, s.height), (s.head_front, s.head_front_top))
        for y in (-hd, hd)
        for z in (s.head_bottom, top)
    ]
    head = mf.Manifold.hull_points(np.asarray(corners))
    nozzle_z = s.head_bottom + 0.45 * (s.head_front_top - s.head_bottom)
    nozzle = mf.Manifold.cylinder(
        s.nozzle_tip - s.head_front + 2e-3, s.nozzle_radius, -1.0, s.segments
    )
    nozzle = nozzle.rotate((0.0, 90.0, 0.0)).translate((s.head_front - 2e-3, 0.0, nozzle_z))
    trigger = _box(
        (s.head_front - 0.012, -0.006, shoulder_top - 0.005),
        (s.head_front - 0.003, 0.006, s.head_bottom + 1e-3),
    )
    solid = mf.Manifold.batch_boolean([body, shoulder, neck, head, nozzle, trigger], mf.OpType.Add)
    out = solid.to_mesh64()
    mesh = trimesh.Trimesh(
        vertices=np.asarray(out.vert_properties, dtype=np.float64)[:, :3],
        faces=np.asarray(out.tri_verts, dtype=np.int64),
        process=True,
    )
    if not mesh.is_watertight or mesh.body_count != 1:
        raise RuntimeError("generated bottle mesh is not a single watertight body")
    return mesh


def write_bottle_mesh(path: str | Path, spec: BottleSpec | None = None) -> Path:
    """Write the generated bottle to ``path`` as an OBJ that reads back bit-identically."""
    header = "skillplan bottle, written by python -m skillplan.skills.objects.bottle_mesh\n"
    header += f"manifold3d {version('manifold3d')}, {spec or BottleSpec()}"
    return write_exact_obj(make_bottle_mesh(spec), path, header)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m skillplan.skills.objects.bottle_mesh OUT.obj")
    print(write_bottle_mesh(sys.argv[1]))

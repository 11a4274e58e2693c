"""The shipped cleaner bottle's dimensions (the mesh generator's input).

The paper pushes the YCB cleaner bottle (Sec. 8.5, App. E.1): it rests upright or on
either of its two large flat sides. Here the bottle is an object file shipped with
the repository (``data/objects/bottle.toml`` naming ``bottle.obj``, written once by
:mod:`skillplan.skills.objects.bottle_mesh`): a body with a stadium cross-section (flat
front and back faces, fully rounded narrow ends, so it cannot rest on a narrow
side), a shoulder, a neck and a sprayer head (slanted top, nozzle and trigger).
Like any object it is loaded by :class:`~skillplan.skills.objects.geometry.ObjectGeometry`.

Object frame: origin at the centre of the bottom face, ``+z`` up the bottle, ``x``
along the 0.08 m width (the nozzle points to ``+x``), ``y`` along the 0.05 m depth
(the large flat faces have normals ``+y`` and ``-y``).

Datasets collected before objects were files record the bottle as these dimensions
(``scene.bottle`` in their manifests); they still load as the shipped bottle.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BottleSpec"]


@dataclass(frozen=True)
class BottleSpec:
    """Dimensions (metres) and mass (kg) of the bottle.

    The shipped mesh was generated from the default dimensions: a 0.08 x 0.05 x
    0.25 m bottle of 0.5 kg (a part-filled spray cleaner), with a uniform-density
    centre of mass. ``segments`` is the number of polygon sides of a full circle;
    ``seam`` the height of the mold seam ridges on the narrow sides.
    """

    width: float = 0.08
    depth: float = 0.05
    body_height: float = 0.16
    shoulder_height: float = 0.025
    neck_radius: float = 0.014
    neck_top: float = 0.21
    head_back: float = -0.03
    head_front: float = 0.025
    head_half_depth: float = 0.016
    head_bottom: float = 0.205
    height: float = 0.25
    head_front_top: float = 0.237
    nozzle_radius: float = 0.006
    nozzle_tip: float = 0.036
    mass: float = 0.5
    segments: int = 24
    seam: float = 0.002

    def __post_init__(self) -> None:
        if not 0 < self.depth < self.width:
            raise ValueError("bottle depth must be positive and smaller than its width")
        if not 0 < self.body_height < self.neck_top < self.height:
            raise ValueError("bottle heights must satisfy 0 < body_height < neck_top < height")
        if self.mass <= 0:
            raise ValueError(f"bottle mass must be positive, got {self.mass}")
        if self.segments < 8:
            raise ValueError("bottle segments must be at least 8")
        if not 0 <= self.seam < self.width / 2 - self.depth / 2:
            raise ValueError("bottle seam must be non-negative and smaller than the flat sides")

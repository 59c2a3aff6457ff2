"""Grain specification: shape, cross-section and material (SI units)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .grains import MAX_CORNERS, grain_diameter, grain_vertices

__all__ = ["Material", "MATERIALS", "ACRYLIC", "WOOD", "STEEL", "GrainSpec", "cluster_mass"]


@dataclass(frozen=True)
class Material:
    """A rigid grain material.

    Attributes:
        name: label.
        density: kg/m^3.
        friction: Coulomb sliding friction coefficient (dimensionless).
        ferromagnetic: whether an energised electromagnet pulls the grain.
        torsional_friction, rolling_friction: resistance to spinning about the contact normal
            and to rolling (m; MuJoCo's condim-6 coefficients).  Both 0 (the default, every
            preset and experiment): sliding friction only (condim 3), so a round segment rolls
            freely.  A probe of the hourglass discrepancy (docs/reproduction.md, section 3).
    """

    name: str
    density: float
    friction: float
    ferromagnetic: bool
    torsional_friction: float = 0.0
    rolling_friction: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.density) and self.density > 0):
            raise ValueError(f"density must be positive (kg/m^3), got {self.density!r}")
        for name in ("friction", "torsional_friction", "rolling_friction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")


# The paper gives the ranges (density 0.9 to 7.5 g/cm^3, friction 0.3 to 0.6)
# for laser-cut acrylic, wood and steel; the individual values are ours,
# chosen inside those ranges from handbook values.
ACRYLIC = Material("acrylic", density=1180.0, friction=0.5, ferromagnetic=False)
WOOD = Material("wood", density=900.0, friction=0.6, ferromagnetic=False)
STEEL = Material("steel", density=7500.0, friction=0.3, ferromagnetic=True)
MATERIALS = {m.name: m for m in (ACRYLIC, WOOD, STEEL)}

_CROSS_SECTIONS = ("round", "square", "beads")


@dataclass(frozen=True)
class GrainSpec:
    """One grain type: its shape, its segments' cross-section and material.

    Attributes:
        n_corners: number of right-angle corners N_c (grain type).
        segment_length: segment length L (m); default 10 mm.
        thickness: segment thickness (m): the diameter of a round segment or
            the side of a square one; default 1.5 mm.
        cross_section: ``"round"`` (capsule segments), ``"square"`` (boxes) or ``"beads"``
            (each segment a chain of overlapping spheres of the thickness, centres one radius
            apart: a round segment with a bumpy surface, bumps about 0.12 radius high, as
            molecular-dynamics grains are often built; volume and mass are the round segment's).
        material: a :class:`Material` or the name of a preset
            (``"acrylic"``, ``"wood"``, ``"steel"``).

    A mixed cluster is simply a list of specs.
    """

    n_corners: int
    segment_length: float = 0.010
    thickness: float = 0.0015
    cross_section: str = "round"
    material: Material = field(default=STEEL)

    def __post_init__(self):
        if isinstance(self.material, str):
            if self.material not in MATERIALS:
                raise ValueError(f"unknown material {self.material!r}; known: {sorted(MATERIALS)}")
            object.__setattr__(self, "material", MATERIALS[self.material])
        if isinstance(self.n_corners, bool) or not isinstance(self.n_corners, (int, np.integer)):
            raise ValueError(f"unknown grain type {self.n_corners!r}: n_corners must be an integer")
        if not 0 <= int(self.n_corners) <= MAX_CORNERS:
            raise ValueError(f"unknown grain type {self.n_corners}: n_corners must be in [0, {MAX_CORNERS}]")
        object.__setattr__(self, "n_corners", int(self.n_corners))
        for name in ("segment_length", "thickness"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive length in metres, got {v!r}")
        if self.thickness >= self.segment_length:
            raise ValueError("thickness must be smaller than segment_length")
        if self.cross_section not in _CROSS_SECTIONS:
            raise ValueError(f"cross_section must be one of {_CROSS_SECTIONS}, got {self.cross_section!r}")

    @property
    def n_segments(self) -> int:
        return self.n_corners + 1

    def vertices(self) -> np.ndarray:
        """Planar centre-line vertices, shape ``(n_corners + 2, 2)``, metres."""
        return grain_vertices(self.n_corners, self.segment_length)

    @property
    def diameter(self) -> float:
        """Grain diameter d_g (m), thickness included."""
        return grain_diameter(self.n_corners, self.segment_length, self.thickness)

    @property
    def segment_volume(self) -> float:
        """Volume of one segment (m^3): a cylinder (round, beads) or square prism of length L."""
        area = self.thickness**2 if self.cross_section == "square" else np.pi * self.thickness**2 / 4
        return float(area * self.segment_length)

    @property
    def volume(self) -> float:
        """Grain volume (m^3): segments times segment volume (corner overlaps ignored,
        which is under 2 % for the default 1.5 mm x 10 mm segments)."""
        return self.n_segments * self.segment_volume

    @property
    def mass(self) -> float:
        """Grain mass (kg)."""
        return self.volume * self.material.density

    def with_(self, **changes) -> "GrainSpec":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def cluster_mass(specs) -> float:
    """Total mass (kg) of a cluster given as a sequence of :class:`GrainSpec`."""
    return float(sum(s.mass for s in specs))

"""Floor 1 of tangle-gym: grain geometry and entanglement, pure NumPy/SciPy (no MuJoCo).

Units are SI throughout (metres, kilograms).
"""
from .entanglement import (Corners, Entanglement, corner_triangles, count_entanglements, triangle_distances,
                           triangles_intersect)
from .grains import MAX_CORNERS, grain_diameter, grain_vertices, smallest_enclosing_circle
from .packing import packing_fraction, pile_height
from .spec import ACRYLIC, MATERIALS, STEEL, WOOD, GrainSpec, Material, cluster_mass

__all__ = [
    "ACRYLIC", "MATERIALS", "MAX_CORNERS", "STEEL", "WOOD", "Corners", "Entanglement", "GrainSpec",
    "Material", "cluster_mass", "corner_triangles", "count_entanglements", "triangle_distances", "grain_diameter",
    "grain_vertices", "packing_fraction", "pile_height", "smallest_enclosing_circle", "triangles_intersect",
]

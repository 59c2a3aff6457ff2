"""Packing measures of a granular pile (paper section 2.1.1); SI units."""
from __future__ import annotations

import numpy as np

__all__ = ["pile_height", "packing_fraction"]


def pile_height(com_z, masses=None, floor_z: float = 0.0) -> float:
    """Pile height G_h = 2 z_com (m).

    Args:
        com_z: (N,) z coordinates (m) of the grains' centres of mass.
        masses: optional (N,) grain masses (kg) to weight the mean; equal
            weights when omitted (homogeneous clusters).
        floor_z: height of the container floor (m).
    """
    z = np.asarray(com_z, dtype=float).ravel()
    if z.size == 0:
        raise ValueError("pile_height needs at least one grain")
    if not np.all(np.isfinite(z)):
        raise ValueError("com_z contains NaN or inf")
    w = None if masses is None else np.asarray(masses, dtype=float).ravel()
    if w is not None and (w.shape != z.shape or np.any(w < 0) or w.sum() <= 0):
        raise ValueError("masses must be non-negative, shaped like com_z, with a positive sum")
    return float(2.0 * (np.average(z, weights=w) - floor_z))


def packing_fraction(grain_volume: float, container_diameter: float, height: float) -> float:
    """Packing fraction P.F. = V_g / V_c for a cylindrical container.

    Args:
        grain_volume: total grain volume V_g (m^3).
        container_diameter: inner diameter d_c (m).
        height: pile height G_h (m), e.g. from :func:`pile_height`.

    Returns:
        V_g / (pi d_c^2 / 4 * G_h), dimensionless.
    """
    for name, v in (("grain_volume", grain_volume), ("container_diameter", container_diameter), ("height", height)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    return float(grain_volume / (np.pi * container_diameter**2 / 4.0 * height))

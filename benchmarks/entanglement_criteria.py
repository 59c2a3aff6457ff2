"""Which of the three entanglement criteria filters the corner pairs of a simulated pile.

Run: python benchmarks/entanglement_criteria.py [--types 1 2 3 4] [--time 10] [--preset fast]
                                            [--mass-g 20] [--seed 0] [--tolerances 0 0.0005 0.0015 0.003]

For each grain type: the entanglement experiment's pile (``--mass-g`` of acrylic grains poured in
0.1 m batches into a container 5 d_g wide, vibrated for ``--time`` s), then, per corner, the
pairs of corners of other grains that pass (iii) (closer than half the hypotenuse), (iii) and
(ii) (bisectors facing), and all three with (i) read at each tolerance (triangles closer than
that count as intersecting; 0 is the strict reading), plus (i) tested in the top view (z
dropped) and the median |n_z| of the corner triangles' normals (1: lying flat).  Twice the pair
count over the corner count is E_c's scale (paper: 3.5 N_c^-0.44).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from tangle_gym.geometry import GrainSpec, corner_triangles, count_entanglements, triangle_distances
from tangle_gym.geometry import triangles_intersect
from tangle_gym.geometry.entanglement import candidate_corner_pairs
from tangle_gym.world import default_config
from tangle_gym.world.granular import pour_and_vibrate


def criteria(polylines, tolerances) -> dict:
    """Per-corner pair counts after each criterion (see the module docstring) of one pile."""
    c = corner_triangles(polylines)
    k = len(c.grain)
    i, j, near, facing = candidate_corner_pairs(c)
    d = triangle_distances(c.tri[i[facing]], c.tri[j[facing]])
    top_a, top_b = c.tri[i[facing]].copy(), c.tri[j[facing]].copy()
    top_a[..., 2] = top_b[..., 2] = 0.0
    u, v = c.tri[:, 0] - c.tri[:, 1], c.tri[:, 2] - c.tri[:, 1]
    n = np.cross(u, v)
    nz = np.abs(n[:, 2]) / np.linalg.norm(n, axis=1)
    out = {"corners": k, "(iii)": 2 * near.sum() / k, "(iii)+(ii)": 2 * facing.sum() / k,
           "top view": 2 * triangles_intersect(top_a, top_b).sum() / k, "|n_z| median": float(np.median(nz))}
    for tol in tolerances:
        out[f"all, tol {tol * 1000:g} mm"] = 2 * (d <= tol).sum() / k
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--types", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--time", type=float, default=10.0, help="vibration time (s)")
    ap.add_argument("--preset", default="fast", choices=["fast", "default", "reference"])
    ap.add_argument("--mass-g", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tolerances", nargs="+", type=float, default=[0.0, 0.0005, 0.0015, 0.003])
    a = ap.parse_args(argv)
    if any(t < 1 for t in a.types) or any(not (np.isfinite(t) and t >= 0) for t in a.tolerances):
        ap.error("--types need corners (>= 1) and --tolerances must be >= 0 (m)")
    print(f"command: python benchmarks/entanglement_criteria.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print("pairs per corner (x2 / corners) passing each criterion; 'all, tol': (iii)+(ii)+(i) with (i) within tol")
    cfg = default_config(a.preset)
    for nc in a.types:
        spec = GrainSpec(nc, material="acrylic")
        n = max(2, int(round(a.mass_g / 1000 / spec.mass)))
        t0 = time.perf_counter()
        r = pour_and_vibrate(cfg, [spec] * n, 5 * spec.diameter, 0.1, seed=a.seed, vibrate_time=a.time,
                             pour_batch_drop=0.1)
        res = criteria(r.polylines, a.tolerances)
        strict = count_entanglements(r.polylines).E_c  # equals 'all, tol 0 mm'
        print(f"type {nc}: {n} grains, {res.pop('corners')} corners, E_c (strict) {strict:.3f}, "
              f"{time.perf_counter() - t0:.0f} s, {'healthy' if r.health.ok else '; '.join(r.health.problems)}")
        print("   " + "  ".join(f"{k}: {v:.3f}" for k, v in res.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

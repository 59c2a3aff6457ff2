"""Benchmark: count_entanglements on a dense random cluster of type-4 grains.

Run: python benchmarks/bench_entanglement.py [--grains 2000] [--repeats 5]
Prints the median wall time of the repeats and, as a same-run baseline, the
time of the k-d tree candidate search alone (the ratio shows what the exact
criteria cost on top of the spatial index).
"""
import argparse
import statistics
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from tangle_gym.geometry import corner_triangles, count_entanglements, grain_vertices


def cluster(n, rng, L=0.01):
    v = grain_vertices(4, L)
    v3 = np.column_stack([v - v.mean(0), np.zeros(len(v))])
    side = (n * (5 * L) ** 3 * 0.05) ** (1 / 3)  # ~ the pile of a poured cluster
    R = Rotation.random(n, random_state=rng).as_matrix()
    return list(np.einsum("gij,vj->gvi", R, v3) + rng.uniform(0, side, (n, 1, 3)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grains", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    polys = cluster(a.grains, np.random.default_rng(0))
    full, base = [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        e = count_entanglements(polys)
        full.append(time.perf_counter() - t)
        c = corner_triangles(polys)
        t = time.perf_counter()
        cKDTree(c.point).query_pairs(0.5 * c.hypotenuse.max(), output_type="ndarray")
        base.append(time.perf_counter() - t)
    m, b = statistics.median(full), statistics.median(base)
    print(f"count_entanglements: {a.grains} type-4 grains ({4 * a.grains} corners), {len(e.pairs)} entangled pairs, "
          f"E_c={e.E_c:.3f} E_g={e.E_g:.3f}")
    print(f"median of {a.repeats}: {m * 1e3:.1f} ms; k-d tree query alone {b * 1e3:.1f} ms; ratio {m / b:.1f}x")


if __name__ == "__main__":
    main()

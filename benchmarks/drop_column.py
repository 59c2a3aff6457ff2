"""How far the grains of a pick really fall: the height of the dropped grain column per grain type and count.

Run: python benchmarks/drop_column.py [--types 0 1 2 3 4] [--n-grains 50 100 150 200]
                                      [--drop-height 0.1] [--preset default] [--seed 0]

A pick places its ``N_g`` grains in a column of non-overlapping layers (``protocol._place_grains``:
one cell of the grain's circumscribed diameter each, up to 35 degrees of tilt) whose *lowest* grain
is ``drop_height`` above the pile.  Released at once (pick physics 0.2.0, or
``protocol.drop_in_layers=False``), the upper layers fall further; since 0.3.0 every preset releases
it a layer at a time, each from ``drop_height`` above what landed before.  For each grain type and count
this prints the column's height (lowest to highest grain centre, m), the layers it takes, and the
speed at which the lowest and the highest grain reach the pile's top (free fall from
``drop_height`` and from ``drop_height`` + column; the 2 mm release gap ignored).  Deterministic:
no simulation, a second or two.
"""
from __future__ import annotations

import argparse

import numpy as np

from tangle_gym.geometry import GrainSpec
from tangle_gym.world import World
from tangle_gym.world.protocol import _place_grains


def column(world: World, grain_type: int, n_grains: int, seed: int = 0) -> dict:
    """Height (m) and layer count of the column a pick releases ``n_grains`` grains of this type in."""
    scene = world.build([GrainSpec(grain_type)] * n_grains, magnet=True)
    pos, _ = _place_grains(scene, np.random.default_rng(seed), 0.0)
    z = np.round(pos[:, 2], 9)
    return dict(height=float(z.max() - z.min()), layers=len(np.unique(z)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--types", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--n-grains", nargs="+", type=int, default=[50, 100, 150, 200])
    ap.add_argument("--drop-height", type=float, default=0.1)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    world = World(a.preset)
    g = world.cfg.solver.gravity
    v_low = np.sqrt(2 * g * a.drop_height)
    print(f"drop height {a.drop_height} m: the lowest grain lands at {v_low:.2f} m/s")
    print(f"{'type':>4} {'N_g':>4} {'layers':>6} {'column m':>9} {'top falls m':>11} {'top lands m/s':>13}")
    for t in a.types:
        for n in a.n_grains:
            c = column(world, t, n, a.seed)
            fall = a.drop_height + c["height"]
            print(f"{t:>4} {n:>4} {c['layers']:>6} {c['height']:>9.3f} {fall:>11.3f} {np.sqrt(2 * g * fall):>13.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: wall time per pick episode and per simulated second, per preset and grain type.

Run: python benchmarks/bench_world.py [--sizes 50,50 100,100] [--presets fast default reference]
                                      [--types 0 4] [--seeds 3] [--target-type spiky]

For each (targets, grains), preset and grain type it picks on ``--seeds`` cached piles and reports
the median wall time of the pick (the pile is generated once per seed and cached, its cost is
shown separately), the wall time per simulated second, the mean picking ratio, and the
speed-up of each preset over the `reference` preset measured in the same run.
"""
import argparse
import statistics
import time

from tangle_gym.geometry import GrainSpec
from tangle_gym.world import PickParams, World


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", default=["50,50"])
    ap.add_argument("--presets", nargs="+", default=["fast", "default", "reference"])
    ap.add_argument("--types", nargs="+", type=int, default=[0, 4])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--target-type", default="spiky")
    a = ap.parse_args()
    print(f"{'N_t,N_g':>8} {'preset':>9} {'type':>4} {'pile s':>7} {'pick s (med)':>12} {'wall/sim':>8} "
          f"{'ratio':>6} {'speed-up vs ref':>15} {'healthy':>8}")
    for size in a.sizes:
        nt, ng = (int(x) for x in size.split(","))
        ref = {}
        rows = []
        for preset in a.presets:
            w = World(preset)
            t = time.perf_counter()
            piles = [w.pile(s, a.target_type, nt) for s in range(a.seeds)]
            pile_s = (time.perf_counter() - t) / a.seeds
            for nc in a.types:
                res = [w.pick(p, PickParams(GrainSpec(nc), grain_count=ng), seed=s) for s, p in enumerate(piles)]
                wall = statistics.median(r.wall_time for r in res)
                per_sim = statistics.median(r.wall_time / r.sim_time for r in res)
                ratio = statistics.mean(r.picking_ratio for r in res)
                healthy = sum(r.health.ok for r in res)
                rows.append((preset, nc, pile_s, wall, per_sim, ratio, healthy))
                if preset == "reference":
                    ref[nc] = wall
        for preset, nc, pile_s, wall, per_sim, ratio, healthy in rows:
            sp = f"{ref[nc] / wall:.2f}x" if nc in ref else "n/a"
            print(f"{nt:>4},{ng:<3} {preset:>9} {nc:>4} {pile_s:>7.1f} {wall:>12.2f} {per_sim:>8.1f} {ratio:>6.3f} "
                  f"{sp:>15} {healthy:>5}/{a.seeds}")


if __name__ == "__main__":
    main()

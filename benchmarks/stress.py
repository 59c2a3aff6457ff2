"""Stress: the hard cases (tangle_gym.world.hard_cases) at every preset, as a health table.

Run: python benchmarks/stress.py [--presets fast default reference] [--cases all] [--seed 0]

Prints, per (case, preset): MuJoCo warnings, NaN, speed blow-ups, escaped / below-floor /
in-wall grains, strands threaded through the wall (``thread``), the largest penetration (mm, and as a fraction of the two geoms'
half-thicknesses: 1 means the centre lines meet and bodies can tunnel; ``pen/h`` by MuJoCo's
contact depth, ``geo/h`` with capsule-box depths read from the poses, which the alarm judges by
default, ``HealthConfig.penetration_depth``), the picked count
and the wall time of the pick, so a user can see where a preset stops being safe.  The
`max counts` case (200 targets, 200 grains) takes minutes at `fast` and far longer at
`reference`.
"""
from __future__ import annotations

import argparse
import shlex
import sys

from tangle_gym.world import World
from tangle_gym.world.hard_cases import HARD_CASES, run_hard_case


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", nargs="+", default=["fast", "default", "reference"])
    ap.add_argument("--cases", nargs="+", default=["all"], help=f"case names: {[c.name for c in HARD_CASES]}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    cases = HARD_CASES if a.cases == ["all"] else [c for c in HARD_CASES if c.name in a.cases]
    print(f"command: python benchmarks/stress.py {shlex.join(sys.argv[1:] if argv is None else argv)}")
    print(f"{'case':>17} {'preset':>9} {'warn':>5} {'nan':>4} {'blowup':>6} {'escaped':>7} {'below':>5} {'inwall':>6} {'thread':>6} "
          f"{'pen mm':>6} {'pen/h':>6} {'geo/h':>6} {'picked':>7} {'pick s':>7} {'healthy':>7}")
    for case in cases:
        for preset in a.presets:

            pile, r = run_hard_case(World(preset, cache_dir=a.cache_dir), case, a.seed)
            ph = pile.health.phases + r.health.phases
            warn = sum(sum(p.warnings.values()) for p in ph)
            print(f"{case.name:>17} {preset:>9} {warn:>5} {int(any(p.nan for p in ph)):>4} "
                  f"{int(any(p.speed_blowup for p in ph)):>6} {max(p.escaped for p in ph):>7} "
                  f"{max(p.below_floor for p in ph):>5} {max(p.grains_in_wall for p in ph):>6} "
                  f"{max(p.targets_in_wall for p in ph):>6} "
                  f"{1000 * max(p.max_penetration for p in ph):>6.2f} {max(p.max_penetration_ratio for p in ph):>6.2f} "
                  f"{max(p.geometric_penetration_ratio for p in ph):>6.2f} "
                  f"{r.n_picked:>3}/{pile.n_targets:<3} {r.wall_time:>7.1f} {str(pile.health.ok and r.health.ok):>7}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

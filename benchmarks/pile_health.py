"""The health of settled piles, one row a pile: what the report flags, strands threaded through
the container wall (per phase), and each phase's deepest contact with the two geoms that
reached it (the report's ``PhaseHealth.deepest_pair``).

Usage::

    python benchmarks/pile_health.py --presets fast default --targets 30 50 --seeds 6 --target-types spiky
    python benchmarks/pile_health.py --presets fast:container.strand_wall_thickness=0.004 --targets 30 --seeds 6

``--presets`` takes ``bench_world.py``'s variants (``preset:section.field=value``).  With
``--cache-dir`` piles are read from (and written to) that cache; a pile file written before
the strands' wall check is judged on load (:meth:`tangle_gym.world.World.pile`); one written
before the report named the deepest pair (session 15) shows ``-`` for it.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.world import World  # noqa: E402


def pile_table(presets, targets, seeds: int, target_types, cache_dir=None) -> list:
    """Print one markdown row a pile and return the rows as dicts."""
    rows = []
    print(f"MuJoCo {mujoco.__version__}")
    print("| preset | targets | seed | healthy | problems | threaded strands (per phase) | settle s | deepest ratio per phase (pair) |")
    print("| --- | --- | ---: | --- | --- | --- | ---: | --- |")
    for label in presets:
        world = World(preset_config(label), cache_dir=cache_dir)
        for nt in targets:
            for tt in target_types:
                for seed in range(seeds):
                    t = time.perf_counter()
                    pile = world.pile(seed, tt, nt)
                    wall_s = time.perf_counter() - t
                    ph = pile.health.phases
                    # the report names each phase's deepest pair (PhaseHealth.deepest_pair); a pile
                    # file written before it did has none
                    deep = ", ".join(f"{p.phase} {p.max_penetration_ratio:.2f} ({p.deepest_pair})"
                                     for p in ph if p.deepest_pair) or "-"
                    threaded = " / ".join(str(p.targets_in_wall) for p in ph)
                    print(f"| {label} | {nt} {tt} | {seed} | {pile.health.ok} | {'; '.join(pile.health.problems) or '-'} "
                          f"| {threaded} | {wall_s:.1f} | {deep} |", flush=True)
                    rows.append(dict(preset=label, n_targets=nt, target_type=tt, seed=seed, ok=pile.health.ok,
                                     threaded=[p.targets_in_wall for p in ph],
                                     worst={p.phase: (p.max_penetration_ratio, p.deepest_pair) for p in ph}))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["fast"])
    ap.add_argument("--targets", type=int, nargs="+", default=[30])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--target-types", nargs="+", default=["spiky", "non-spiky"])
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    rows = pile_table(a.presets, a.targets, a.seeds, a.target_types, a.cache_dir)
    print("\n| preset | targets | piles | healthy | with a threaded strand at the end |")
    print("| --- | --- | ---: | ---: | ---: |")
    for label in a.presets:
        for nt in a.targets:
            for tt in a.target_types:
                rs = [r for r in rows if (r["preset"], r["n_targets"], r["target_type"]) == (label, nt, tt)]
                print(f"| {label} | {nt} {tt} | {len(rs)} | {sum(r['ok'] for r in rs)} | "
                      f"{sum(r['threaded'][-1] > 0 for r in rs)} |")


if __name__ == "__main__":
    main()

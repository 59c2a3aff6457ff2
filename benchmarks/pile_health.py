"""The health of settled piles, one row a pile: what the report flags, strands threaded through
the container wall (per phase), and each phase's deepest contact with the kinds of geoms that
reached it.

Usage::

    python benchmarks/pile_health.py --presets fast default --targets 30 50 --seeds 6 --target-types spiky
    python benchmarks/pile_health.py --presets fast:container.strand_wall_thickness=0.004 --targets 30 --seeds 6

``--presets`` takes ``bench_world.py``'s variants (``preset:section.field=value``).  With
``--cache-dir`` piles are read from (and written to) that cache; a pile file written before
the strands' wall check is judged on load (:meth:`tangle_gym.world.World.pile`), but its
per-phase deepest contacts are then unknown (``-``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.world import World  # noqa: E402
from tangle_gym.world import health as H  # noqa: E402


def pile_table(presets, targets, seeds: int, target_types, cache_dir=None) -> list:
    """Print one markdown row a pile and return the rows as dicts."""
    worst = {}
    sample = H.HealthMonitor.sample

    def spy(self, data, steps=0):  # the monitor's own sample, and which pair was deepest
        sample(self, data, steps)
        if data.ncon:
            c, n, h = data.contact, data.ncon, self.half_thickness
            r = -c.dist[:n] / (h[c.geom1[:n]] + h[c.geom2[:n]])
            i = int(np.argmax(r))
            if r[i] > worst.get(self._phase.phase, (0.0,))[0]:
                worst[self._phase.phase] = (float(r[i]), int(c.geom1[i]), int(c.geom2[i]))

    rows = []
    H.HealthMonitor.sample = spy
    try:
        print(f"MuJoCo {mujoco.__version__}")
        print("| preset | targets | seed | healthy | problems | threaded strands (per phase) | settle s | deepest ratio per phase (pair) |")
        print("| --- | --- | ---: | --- | --- | --- | ---: | --- |")
        for label in presets:
            world = World(preset_config(label), cache_dir=cache_dir)
            cfg = world.cfg
            for nt in targets:
                for tt in target_types:
                    m = world.build(n_targets=nt, target_type=tt).model
                    spike = np.isclose(m.geom_size[:, 1], cfg.targets.spike_length / 2) & (tt == "spiky")

                    def kind(g):
                        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                            return "wall"
                        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                            return "floor"  # the container's floor disk, the ground plane
                        return "spike" if spike[g] else "stem"

                    for seed in range(seeds):
                        worst.clear()
                        t = time.perf_counter()
                        pile = world.pile(seed, tt, nt)
                        wall_s = time.perf_counter() - t
                        ph = pile.health.phases
                        deep = ", ".join(f"{p} {r:.2f} ({kind(a)}-{kind(b)})" for p, (r, a, b) in worst.items()) or "-"
                        threaded = " / ".join(str(p.targets_in_wall) for p in ph)
                        print(f"| {label} | {nt} {tt} | {seed} | {pile.health.ok} | {'; '.join(pile.health.problems) or '-'} "
                              f"| {threaded} | {wall_s:.1f} | {deep} |", flush=True)
                        rows.append(dict(preset=label, n_targets=nt, target_type=tt, seed=seed, ok=pile.health.ok,
                                         threaded=[p.targets_in_wall for p in ph], worst=dict(worst)))
    finally:
        H.HealthMonitor.sample = sample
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

"""Where a pick's wall time goes, phase by phase, for presets and their variants on the same piles.

Run: python benchmarks/phase_times.py [--presets default default:solver.impact_substeps=1+speculative]
                                      [--target-type non-spiky] [--nt 50] [--ng 50] [--grain-type 4]
                                      [--seeds 3] [--pile-preset default] [--cache-dir DIR]

Every label is a preset or a ``bench_world.py`` variant (``default:solver.impact_substeps=1``), with
``+speculative`` to switch on MuJoCo's speculative contacts (``mjENBL_SPECULATIVE``, MuJoCo >= 4.0)
in the pick.  All labels pick on the same piles, made once with ``--pile-preset`` (so a variant of
the pick physics is compared on exactly the piles of its preset), with pick seed = pile seed = s.
Per pick it prints the picked count, the wall seconds of each phase (from the observer's
timestamps, every 10 steps), the share of the drop spent in impact sub-steps, and the deepest
penetration of each phase (fraction of the two geoms' half-thicknesses).  Wall times are for
comparing labels of the same run.
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import mujoco

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.geometry import GrainSpec  # noqa: E402
from tangle_gym.world import PickParams, World  # noqa: E402

PHASES = ("drop", "approach", "lift", "hold")


def timed_pick(world: World, pile, params: PickParams, seed: int, speculative: bool) -> dict:
    scene = world.scene(pile, params)
    flag = int(mujoco.mjtEnableBit.mjENBL_SPECULATIVE)
    opt = scene.model.opt
    old = opt.enableflags
    if speculative:
        opt.enableflags = old | flag
    stamps, fine = [], []
    dt = world.cfg.solver.timestep

    def observer(phase, sc, d):
        stamps.append((phase, time.perf_counter()))
        if phase == "drop":
            fine.append(sc.model.opt.timestep < dt)

    t0 = time.perf_counter()
    try:
        r = world.pick(pile, params, seed=seed, observer=observer)
    finally:
        opt.enableflags = old  # the scene is cached and shared
    end = dict(stamps)  # each phase's last timestamp
    wall, start = {}, t0
    for phase in PHASES:
        if phase in end:
            wall[phase] = end[phase] - start
            start = end[phase]
    return dict(picked=r.n_picked, wall=r.wall_time, phase_wall=wall, fine=sum(fine) / max(len(fine), 1),
                pen={p.phase: p.max_penetration_ratio for p in r.health.phases}, ok=r.health.ok,
                sim={k: v for k, v in r.phase_times.items() if k in PHASES})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", nargs="+", default=["default"])
    ap.add_argument("--target-type", default="non-spiky")
    ap.add_argument("--nt", type=int, default=50)
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--grain-type", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--pile-preset", default="default")
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    print(f"command: python benchmarks/phase_times.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    pile_world = World(preset_config(a.pile_preset), cache_dir=a.cache_dir)
    params = PickParams(GrainSpec(a.grain_type), grain_count=a.ng)
    worlds = {}
    for label in a.presets:
        name, plus, extra = label.partition("+")
        if plus and extra != "speculative":
            raise SystemExit(f"unknown option +{extra} in {label!r}: only +speculative")
        cfg = preset_config(name)
        if cfg.targets != pile_world.cfg.targets or cfg.container != pile_world.cfg.container:
            raise SystemExit(f"{label!r} models other targets or another container than --pile-preset "
                             f"{a.pile_preset!r}: its picks cannot use those piles")
        worlds[label] = (World(cfg), bool(plus))
    rows = {label: [] for label in a.presets}
    print(f"{a.nt} {a.target_type} targets, {a.ng} type-{a.grain_type} grains; piles of {a.pile_preset}")
    print(f"{'label':>44} {'seed':>4} {'picked':>6} {'pick s':>7} " + " ".join(f"{p:>8}" for p in PHASES)
          + f" {'fine':>5}  max penetration per phase")
    for s in range(a.seeds):
        # the pile check in pick() compares the pile's key with the config: a variant's key differs,
        # so it gets the pile under its own key (the same state)
        pile = pile_world.pile(s, a.target_type, a.nt)
        for label, (w, spec) in worlds.items():
            p = dataclasses.replace(pile, key=w.cfg.pile_key(pile.n_targets, pile.target_type, pile.seed))
            r = timed_pick(w, p, params, s, spec)
            rows[label].append(r)
            pen = " ".join(f"{k}={v:.2f}" for k, v in r["pen"].items())
            print(f"{label:>44} {s:>4} {r['picked']:>6} {r['wall']:>7.2f} "
                  + " ".join(f"{r['phase_wall'].get(ph, 0):>8.2f}" for ph in PHASES)
                  + f" {r['fine']:>5.2f}  {pen}{'' if r['ok'] else '  UNHEALTHY'}", flush=True)
    print("\nmedians:")
    for label, rs in rows.items():
        med = {ph: statistics.median(r["phase_wall"].get(ph, 0) for r in rs) for ph in PHASES}
        sim = {ph: statistics.median(r["sim"].get(ph, 0) for r in rs) for ph in PHASES}
        print(f"{label:>44} pick {statistics.median(r['wall'] for r in rs):6.2f} s; "
              + ", ".join(f"{ph} {med[ph]:.2f} s ({sim[ph]:.3f} s sim)" for ph in PHASES)
              + f"; picked {[r['picked'] for r in rs]}")


if __name__ == "__main__":
    main()

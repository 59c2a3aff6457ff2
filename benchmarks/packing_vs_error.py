"""Speed against error, the packing-fraction half: the packing experiment's pile under each setting.

Run: python benchmarks/packing_vs_error.py [--settings all] [--types 0 4] [--seeds 3] [--segments 200]
                                           [--time 2] [--out benchmarks/results/packing_vs_error.csv]

The settings are ``speed_vs_error.py``'s (one fidelity knob changed from ``reference``, and the
``default`` and ``fast`` presets).  Those that leave everything a grain-only scene simulates as
``reference`` has it (the solver and contact constants, ``SolverConfig``; the health bounds) cannot
move a packing fraction: strand links, spikes, strand armature and the pick protocol's durations.
They are listed as such and not run.  For every other setting, grain type (``--types``) and seed
(0 to ``--seeds`` - 1), it pours ``--segments`` segments of acrylic grains into the packing
experiment's 50 mm x 100 mm cylinder (batched pour, 0.1 m), vibrates them ``--time`` s (0.5 mm,
30 Hz) and measures the packing fraction (``tangle_gym.experiments.packing.measure``; the paper's
set-up is 800 segments and 10 s, which ``--segments 800 --time 10`` runs, at about 4x and 5x the
cost).

Printed per setting and type: the mean packing fraction, its difference to ``reference`` paired by
seed (same pour, same vibration) with a 95 % t interval, the wall time per pile (median) and
``reference``'s over it (speed-up, medians of the same run), and the healthy piles.  Rows are
appended to ``--out`` (a stopped run resumes; rows carry the setting's settle key, so a row of other
physics is never reported).  Wall times are only comparable within one run.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from speed_vs_error import _settings  # noqa: E402

from tangle_gym.experiments.fitting import mean_ci  # noqa: E402
from tangle_gym.experiments.packing import measure  # noqa: E402
from tangle_gym.experiments.runner import read_rows, run_tasks  # noqa: E402

FIELDS = ["setting", "config_key", "n_corners", "n_segments", "vibrate_time", "seed", "packing_fraction", "healthy",
          "problems", "sim_s", "wall_s"]
D_C = 0.05  # the packing experiment's container diameter (m)


def grain_settings(names) -> tuple[dict, list]:
    """(name -> WorldConfig of the settings a packing pile can tell from reference, names that it cannot)."""
    all_ = _settings()
    names = list(all_) if names == ["all"] else names
    unknown = [n for n in names if n not in all_]
    if unknown:
        raise SystemExit(f"unknown settings {unknown}; known: {list(all_)}")
    ref = all_["reference"]
    run, same = {"reference": ref}, []
    for n in names:
        c = all_[n]
        if n == "reference":
            continue
        if c.solver == ref.solver and c.health == ref.health:
            same.append(n)
        else:
            run[n] = c
    return run, same


def pile(setting, config_key, n_corners, n_segments, vibrate_time, seed) -> dict:
    """One pile of the sweep (a ``runner.run_tasks`` task): the measured columns of its row."""
    cfg = _settings()[setting]
    if cfg.settle_key() != config_key:
        raise RuntimeError(f"{setting}: planned for config {config_key}, this checkout's is {cfg.settle_key()}")
    nc = int(n_corners)
    r = measure(cfg, nc, "acrylic", int(n_segments) // (nc + 1), D_C, int(seed), float(vibrate_time),
                pour_batch_drop="0.1")
    return {k: r[k] for k in FIELDS[6:]}


def run(args, settings) -> list[dict]:
    """Measure the piles not yet in ``--out`` (the project's resumable runner); return every row there."""
    tasks = [dict(setting=name, config_key=cfg.settle_key(), n_corners=nc,
                  n_segments=(args.segments // (nc + 1)) * (nc + 1), vibrate_time=float(args.time), seed=seed)
             for name, cfg in settings.items() for nc in args.types for seed in range(args.seeds)]
    run_tasks(pile, tasks, args.out, FIELDS, label="packing piles")
    return read_rows(args.out)


def report(args, settings, same, rows) -> list[dict]:
    """Print the table; returns its rows (one per setting and type)."""
    keys = {n: c.settle_key() for n, c in settings.items()}
    seeds = {str(s) for s in range(args.seeds)}
    cur = [r for r in rows if keys.get(r["setting"]) == r["config_key"] and r["vibrate_time"] == str(float(args.time))
           and r["seed"] in seeds]
    print(f"command: python benchmarks/packing_vs_error.py {' '.join(sys.argv[1:])}")
    print(f"packing fraction, acrylic, about {args.segments} segments in {D_C * 1000:.0f} mm, {args.time:g} s of vibration, "
          f"seeds 0 to {args.seeds - 1}; differences paired by seed against reference (95 % t interval)")
    print(f"{'setting':>22} {'type':>4} {'P.F.':>7} {'minus ref':>10} {'95 % CI':>8} {'pile s':>7} {'x ref':>6} {'healthy':>7}")
    out = []
    for nc in args.types:
        by = {}
        for r in cur:
            if r["n_corners"] == str(nc):
                by.setdefault(r["setting"], {})[r["seed"]] = r
        ref = by.get("reference", {})
        t_ref = statistics.median(float(r["wall_s"]) for r in ref.values()) if ref else float("nan")
        for name in settings:
            got = by.get(name, {})
            if not got:
                continue
            pf = np.array([float(r["packing_fraction"]) for r in got.values()])
            paired = [float(got[s]["packing_fraction"]) - float(ref[s]["packing_fraction"]) for s in got if s in ref]
            t = statistics.median(float(r["wall_s"]) for r in got.values())
            d = float(np.mean(paired)) if paired and name != "reference" else float("nan")
            ci = mean_ci(paired) if name != "reference" else float("nan")
            healthy = sum(int(r["healthy"]) for r in got.values())
            out.append(dict(setting=name, n_corners=nc, pf=float(pf.mean()), diff=d, ci=ci, wall_s=t,
                            speedup=t_ref / t, healthy=healthy, n=len(got)))
            print(f"{name:>22} {nc:>4} {pf.mean():>7.4f} {d:>+10.4f} {ci:>8.4f} {t:>7.1f} {t_ref / t:>6.2f} "
                  f"{healthy:>4}/{len(got)}")
    if same:
        print("the same as reference in a grain-only scene (they change only the strands or the pick protocol), "
              "not run: " + ", ".join(same))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--settings", nargs="+", default=["all"])
    ap.add_argument("--types", type=int, nargs="+", default=[0, 4])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--segments", type=int, default=200)
    ap.add_argument("--time", type=float, default=2.0, help="vibration (s)")
    ap.add_argument("--out", default="benchmarks/results/packing_vs_error.csv")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.segments < 1 or args.time < 0 or any(not 0 <= t <= 8 for t in args.types):
        raise SystemExit("--seeds and --segments must be positive, --time >= 0, --types in 0..8")
    settings, same = grain_settings(args.settings)
    rows = read_rows(args.out) if args.report_only else run(args, settings)
    return report(args, settings, same, rows)


if __name__ == "__main__":
    main()

"""Packing fraction of grain types 0..4 (paper 2.1.1, Fig. 1C, D, F).

    python -m tangle_gym.experiments.packing [--quick] [--replicas 3] [--seed 0] [--preset default]
           [--sweeps types materials mass ratio] [--workers 2] [--out results/packing]

Set-up (paper): 800 segments poured into a cylinder of 50 mm diameter and 100 mm height and
vibrated for 10 s; the height G_h = 2 z_com; P.F. = V_g / (pi d_c^2 / 4 G_h).  Sweeps:

* ``types``: grain types 0..4 in acrylic (P.F. = 0.31 e^(-0.43 N_c) in the paper);
* ``materials``: types 0..4 in wood and steel (and acrylic without the types sweep; the paper:
  no notable effect);
* ``mass``: acrylic, granular mass 1 to 30 g in the same container, per grain type (Fig. 1D; the
  paper: a rise from 1 to 5 g, a plateau above 20 g, over 60 % variation for N_c = 0 and under
  5 % for N_c = 4);
* ``ratio``: acrylic, container diameter 2 to 6 grain diameters, per grain type (Fig. 1F), with
  the ``types`` sweep's 800 segments.

``--types`` restricts every sweep to some grain types.

``--quick`` uses 200 segments and 0.5 s of vibration (minutes on 2 cores).  Outputs in
``--out``: ``packing.csv`` (one row per replica, resumable), ``packing.png`` and the printed
fit of P.F. = a e^(b N_c) beside the paper's constants.  The vibration is vertical, 0.5 mm at
30 Hz (``replica``'s ``amplitude`` and ``frequency``; the paper's rig is not specified further).
The grains are poured in batches that fall at most ``--pour-batch-drop`` (0.1 m; ``none``: all
at once, as every result before that option was made).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..geometry import GrainSpec, MATERIALS, packing_fraction, pile_height
from ..world import default_config
from ..world.granular import pour_and_vibrate
from .fitting import compare_table, fit_exponential, pyplot, save_figure
from .runner import (POUR_BATCH_DROP, add_pour_option, add_report_only, checked_config, collect, report_flagged,
                     run_key, sources)
from .runner import pour_batch_drop as batch_drop

PAPER = {"a": 0.31, "b": -0.43}
TASK_FIELDS = ["sweep", "n_corners", "material", "n_grains", "container_diameter", "replica", "seed", "preset",
               "vibrate_time", "pour_batch_drop", "config_key"]
RESULT_FIELDS = ["n_segments", "mass_g", "d_c_over_d_g", "pile_height", "packing_fraction", "healthy", "problems",
                 "sim_s", "wall_s"]


def replica(sweep, n_corners, material, n_grains, container_diameter, replica, seed, preset, vibrate_time,
            pour_batch_drop="none", config_key=None, amplitude=0.0005, frequency=30.0) -> dict:
    """One poured and vibrated pile; returns the measured row."""
    return measure(checked_config(preset, config_key, settled=True), n_corners, material, n_grains,
                   container_diameter, seed, vibrate_time, pour_batch_drop, amplitude, frequency)


def measure(cfg, n_corners, material, n_grains, container_diameter, seed, vibrate_time, pour_batch_drop="none",
            amplitude=0.0005, frequency=30.0) -> dict:
    """:func:`replica` under any :class:`WorldConfig` ``cfg`` (e.g. one fidelity knob changed:
    ``benchmarks/packing_vs_error.py``): the measured row of one poured and vibrated pile in a
    container ``container_diameter`` (m) wide and 0.1 m tall."""
    spec = GrainSpec(int(n_corners), material=material)
    r = pour_and_vibrate(cfg, [spec] * int(n_grains), float(container_diameter), 0.1, seed=int(seed),
                         vibrate_time=float(vibrate_time), amplitude=amplitude, frequency=frequency,
                         pour_batch_drop=batch_drop(pour_batch_drop))
    gh = pile_height(r.com_z, floor_z=0.0)
    return dict(n_segments=int(n_grains) * (int(n_corners) + 1), mass_g=round(float(r.masses.sum()) * 1000, 4),
                d_c_over_d_g=round(float(container_diameter) / spec.diameter, 3), pile_height=round(gh, 6),
                # V_g as the paper counts it: segments x segment volume (the simulated capsules' rounded
                # ends add volume that the real laser-cut segments do not have)
                packing_fraction=round(packing_fraction(int(n_grains) * spec.volume, float(container_diameter), gh), 5),
                healthy=int(r.health.ok), problems="; ".join(r.health.problems), sim_s=round(r.sim_time, 3),
                wall_s=round(r.wall_time, 2))


def plan(args) -> list[dict]:
    n_seg = 200 if args.quick else 800
    vib = 0.5 if args.quick else 10.0
    d_c = 0.05
    ck = run_key(default_config(args.preset), settled=True)  # replicas of other physics are never reused on resume
    pour = getattr(args, "pour_batch_drop", POUR_BATCH_DROP)
    tasks = []

    def add(sweep, nc, mat, n, dc):
        for k in range(args.replicas):
            tasks.append(dict(sweep=sweep, n_corners=nc, material=mat, n_grains=int(n), container_diameter=round(dc, 5),
                              replica=k, seed=args.seed + k, preset=args.preset, vibrate_time=vib, pour_batch_drop=pour,
                              config_key=ck))

    types = sorted(set(getattr(args, "types", None) or range(5)))
    if "types" in args.sweeps:
        for nc in types:
            add("types", nc, "acrylic", n_seg // (nc + 1), d_c)
    if "materials" in args.sweeps:  # acrylic is the types sweep
        for mat in (m for m in MATERIALS if m != "acrylic" or "types" not in args.sweeps):
            for nc in types:
                add("materials", nc, mat, n_seg // (nc + 1), d_c)
    if "mass" in args.sweeps:
        for nc in types:
            spec = GrainSpec(nc, material="acrylic")
            for grams in ((1, 5, 10) if args.quick else (1, 5, 10, 20, 30)):
                add("mass", nc, "acrylic", max(1, round(grams / 1000 / spec.mass)), d_c)
    if "ratio" in args.sweeps:
        for nc in types:
            spec = GrainSpec(nc, material="acrylic")
            for ratio in ((2, 4, 6) if args.quick else (2, 3, 4, 5, 6)):
                add("ratio", nc, "acrylic", n_seg // (nc + 1), ratio * spec.diameter)
    return tasks


def report(rows: list[dict], out: Path, plot: bool = True) -> dict:
    """Print the tables and the fit of ``rows``; save the plot in ``out`` unless ``plot`` is False."""
    ty = [r for r in rows if r["sweep"] in ("types", "materials") and r["material"] == "acrylic"]
    nc = np.array([float(r["n_corners"]) for r in ty])
    pf = np.array([float(r["packing_fraction"]) for r in ty])
    fit = {}
    print("\nP.F. per grain type (acrylic unless stated): mean +- std over replicas")
    for sweep in ("types", "materials"):
        for mat in sorted({r["material"] for r in rows if r["sweep"] == sweep}):
            line = []
            for c in range(5):
                v = [float(r["packing_fraction"]) for r in rows
                     if r["sweep"] == sweep and r["material"] == mat and int(r["n_corners"]) == c]
                if v:
                    line.append(f"N_c={c}: {np.mean(v):.3f}+-{np.std(v):.3f}")
            if line:
                print(f"  {sweep:>9} {mat:>8}: " + "  ".join(line))
    if len(np.unique(nc)) >= 2:
        a, b = fit_exponential(nc, pf)
        fit = {"a": a, "b": b}
        print()
        print(compare_table("P.F. = a exp(b N_c)", fit, PAPER))
    for sweep, xkey, label in (("mass", "mass_g", "granular mass (g)"), ("ratio", "d_c_over_d_g", "d_c / d_g")):
        for c, (xs, pfs, _) in _curves(rows, sweep, xkey).items():
            print(f"\n{sweep} sweep, type {c}: " + "  ".join(f"{label} {x:g}: {v:.3f}" for x, v in zip(xs, pfs)))
            if sweep == "mass" and len(xs) >= 2:  # the paper: over 60 % for N_c = 0, under 5 % for N_c = 4
                print(f"  variation over the masses (max - min) / min: {(max(pfs) - min(pfs)) / min(pfs):.0%}")
    if plot:
        _plot(rows, fit, out / "packing.png")
    return fit


def _curves(rows, sweep: str, xkey: str) -> dict:
    """Per grain type of ``sweep``'s rows: (sorted values of ``xkey``, mean P.F. at each, std)."""
    out = {}
    for c in sorted({int(r["n_corners"]) for r in rows if r["sweep"] == sweep}):
        sel = [r for r in rows if r["sweep"] == sweep and int(r["n_corners"]) == c]
        xs = sorted({float(r[xkey]) for r in sel})
        pf = [[float(r["packing_fraction"]) for r in sel if float(r[xkey]) == x] for x in xs]
        out[c] = (xs, [np.mean(v) for v in pf], [np.std(v) for v in pf])
    return out


def _plot(rows, fit, path):
    plt = pyplot()
    if plt is None:
        return
    panels = [s for s in ("types", "mass", "ratio") if any(r["sweep"] == s for r in rows)] or ["types"]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 3.6), squeeze=False)
    for ax, sweep in zip(axes[0], panels):
        if sweep == "types":
            for i, mat in enumerate(sorted({r["material"] for r in rows if r["sweep"] in ("types", "materials")})):
                sel = [r for r in rows if r["sweep"] in ("types", "materials") and r["material"] == mat]
                cs = sorted({int(r["n_corners"]) for r in sel})
                m = [np.mean([float(r["packing_fraction"]) for r in sel if int(r["n_corners"]) == c]) for c in cs]
                s = [np.std([float(r["packing_fraction"]) for r in sel if int(r["n_corners"]) == c]) for c in cs]
                ax.errorbar(np.array(cs) + 0.06 * i, m, yerr=s, fmt="o", capsize=3, label=f"ours, {mat}")
            x = np.linspace(0, 4, 50)
            ax.plot(x, PAPER["a"] * np.exp(PAPER["b"] * x), "k--", label="paper 0.31 e^(-0.43 N_c)")
            if fit:
                ax.plot(x, fit["a"] * np.exp(fit["b"] * x), "C3-", lw=1, label=f"fit {fit['a']:.2f} e^({fit['b']:.2f} N_c)")
            ax.set_xlabel("number of corners N_c")
        else:
            key = "mass_g" if sweep == "mass" else "d_c_over_d_g"
            for c, (xs, m, s) in _curves(rows, sweep, key).items():
                ax.errorbar(xs, m, yerr=s, fmt="o-", ms=3, capsize=3, label=f"ours, type {c} acrylic")
            ax.set_xlabel("granular mass (g)" if sweep == "mass" else "container / grain diameter")
        ax.set_ylabel("packing fraction")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))  # beside the panel: curves fill it
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tangle-gym packing", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="200 segments, 0.5 s vibration")
    ap.add_argument("--replicas", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="default", choices=["fast", "default", "reference"])
    ap.add_argument("--sweeps", nargs="+", default=["types", "materials", "mass", "ratio"],
                    choices=["types", "materials", "mass", "ratio"])
    ap.add_argument("--types", nargs="+", type=int, default=None, choices=range(5),
                    help="grain types of every sweep (default 0..4)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="results/packing")
    add_pour_option(ap)
    add_report_only(ap, merge=True)
    a = ap.parse_args(argv)
    if a.replicas < 1:
        ap.error("--replicas must be >= 1")
    out = Path(a.out)
    rows = collect(a, replica, plan(a), out / "packing.csv", TASK_FIELDS + RESULT_FIELDS, workers=a.workers,
                   label="packing")
    print(f"command: python -m tangle_gym.experiments.packing {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"raw results: {sources(a, out / 'packing.csv')} ({len(rows)} replicas, "
          f"{sum(int(r['healthy']) for r in rows)} healthy)")
    report(rows, out)
    report_flagged(rows, lambda good: report(good, out, plot=False),
                   ["sweep", "n_corners", "material", "n_grains", "container_diameter", "replica"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

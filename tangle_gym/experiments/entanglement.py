"""Entangled corners and grains per grain type (paper 2.1.2, Fig. 1H, I).

    python -m tangle_gym.experiments.entanglement [--quick] [--replicas 3] [--seed 0] [--preset default]
           [--workers 2] [--out results/entanglement]

Set-up (paper): 20 g of grains poured into a container five grain diameters wide and vibrated
for 10 s; every corner's entangled external corners (E_c, mean per corner) and every grain's
entangled grains (E_g, mean per grain) by the geometry criteria
(:func:`tangle_gym.geometry.count_entanglements`), over time.  Paper: E_c = 3.5 N_c^-0.44,
E_g = 3.5 N_c^0.57 for grain types 1..4 (type 0 has no corners).

``--quick``: 5 g and 0.5 s of vibration.  Outputs in ``--out``: ``entanglement.csv`` (one row
per replica: means over the vibration), ``entanglement_time.csv`` (E_c, E_g at every sample),
``entanglement.png`` and the printed power-law fits beside the paper's constants.  Each count is
made twice: by the strict criteria (E_c, E_g) and with triangles within one grain thickness of
each other counting as intersecting (E_c_touch, E_g_touch; see
:mod:`tangle_gym.geometry.entanglement`).  Acrylic
grains; vertical vibration as in the packing experiment; the container is 100 mm tall.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..geometry import GrainSpec, count_entanglements
from ..world import default_config
from ..world.granular import pour_and_vibrate
from .fitting import compare_table, fit_power, pyplot, save_figure
from .runner import add_pour_option, add_report_only, append_rows, checked_config, collect, read_rows, read_series
from .runner import pour_batch_drop as batch_drop
from .runner import report_flagged, run_key, same_runs, sources

PAPER = {"E_c": {"a": 3.5, "b": -0.44}, "E_g": {"a": 3.5, "b": 0.57}}
TASK_FIELDS = ["n_corners", "mass_g", "replica", "seed", "preset", "vibrate_time", "pour_batch_drop", "config_key"]
SERIES_FIELDS = ["n_corners", "mass_g", "replica", "seed", "preset", "pour_batch_drop", "config_key"]
RESULT_FIELDS = ["n_grains", "container_diameter", "E_c", "E_g", "E_c_final", "E_g_final", "E_c_touch", "E_g_touch",
                 "n_samples", "healthy", "problems", "sim_s", "wall_s"]


def replica(n_corners, mass_g, replica, seed, preset, vibrate_time, pour_batch_drop="none", config_key=None,
            out_dir=None, sample_every=0.1) -> dict:
    """One poured, vibrated cluster; E_c and E_g averaged over the vibration samples, by the strict
    criteria and (``E_c_touch``, ``E_g_touch``) with triangles within one grain thickness of each
    other counting as intersecting (:func:`count_entanglements`' ``tolerance``)."""
    spec = GrainSpec(int(n_corners), material="acrylic")
    n = max(1, int(round(float(mass_g) / 1000 / spec.mass)))
    d_c = 5 * spec.diameter
    r = pour_and_vibrate(checked_config(preset, config_key, settled=True), [spec] * n, d_c, 0.1, seed=int(seed),
                         vibrate_time=float(vibrate_time), sample_every=sample_every,
                         pour_batch_drop=batch_drop(pour_batch_drop))
    samples = r.samples or [(float(vibrate_time), r.polylines)]
    strict = [count_entanglements(p) for _, p in samples]
    touch = [count_entanglements(p, tolerance=spec.thickness) for _, p in samples]
    final = count_entanglements(r.polylines) if r.samples else strict[0]  # no samples: strict[0] counted the final pile
    if out_dir is not None and r.samples:
        task = dict(n_corners=n_corners, mass_g=mass_g, replica=replica, seed=seed, preset=preset,
                    pour_batch_drop=pour_batch_drop, config_key=config_key)
        append_rows(Path(out_dir) / "entanglement_time.csv", SERIES_FIELDS + ["t", "E_c", "E_g", "E_c_touch", "E_g_touch"],
                    [dict(task, t=round(t, 4), E_c=e.E_c, E_g=e.E_g, E_c_touch=et.E_c, E_g_touch=et.E_g)
                     for (t, _), e, et in zip(samples, strict, touch)])

    def mean(es, k):
        return round(float(np.mean([getattr(e, k) for e in es])), 4)

    return dict(n_grains=n, container_diameter=round(d_c, 5), E_c=mean(strict, "E_c"), E_g=mean(strict, "E_g"),
                E_c_final=round(final.E_c, 4), E_g_final=round(final.E_g, 4), E_c_touch=mean(touch, "E_c"),
                E_g_touch=mean(touch, "E_g"), n_samples=len(r.samples), healthy=int(r.health.ok),
                problems="; ".join(r.health.problems), sim_s=round(r.sim_time, 3), wall_s=round(r.wall_time, 2))


def report(rows, out: Path, series: list[dict] | None = None, plot: bool = True) -> dict:
    """Print the table and fits of ``rows`` and save the plot in ``out`` (unless ``plot`` is False);
    ``series``: the time series rows to plot (default: ``out``'s ``entanglement_time.csv``), matched
    to ``rows`` by their task columns."""
    fits = {}
    keys = ("E_c", "E_g", "E_c_touch", "E_g_touch")
    print("\nmean over the vibration (mean +- standard error over replicas); _touch: triangles within one "
          "grain thickness count as intersecting")
    print(f"{'N_c':>4} {'grains':>6} " + " ".join(f"{k:>15}" for k in keys))
    for c in sorted({int(r["n_corners"]) for r in rows}):
        sel = [r for r in rows if int(r["n_corners"]) == c]
        line = [f"{c:>4} {sel[0]['n_grains']:>6}"]
        for k in keys:
            v = np.array([float(r[k]) for r in sel])
            se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
            line.append(f"{v.mean():>8.3f} +-{se:>5.3f}")
        print(" ".join(line))
    nc = np.array([float(r["n_corners"]) for r in rows])
    for k in keys:
        y = np.array([float(r[k]) for r in rows])
        if len(np.unique(nc)) >= 2 and np.all(y > 0):
            a, b = fit_power(nc, y)
            fits[k] = {"a": a, "b": b}
            print()
            print(compare_table(f"{k} = a N_c^b", fits[k], PAPER[k[:3]]))
    if plot:
        series = same_runs(read_rows(out / "entanglement_time.csv") if series is None else series, rows, SERIES_FIELDS)
        _plot(rows, series, fits, out / "entanglement.png")
    return fits


def _plot(rows, series, fits, path):
    plt = pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, k in zip(axes, ("E_c", "E_g")):
        for c in sorted({int(r["n_corners"]) for r in series}):
            sel = [r for r in series if int(r["n_corners"]) == c and r["replica"] == "0"]
            ax.plot([float(r["t"]) for r in sel], [float(r[k]) for r in sel], label=f"type {c}")
        ax.set_xlabel("time in the vibration (s)")
        ax.set_ylabel(k + (" (entangled corners per corner)" if k == "E_c" else " (entangled grains per grain)"))
        ins = ax.inset_axes([0.62, 0.62, 0.35, 0.33])
        cs = sorted({int(r["n_corners"]) for r in rows})
        m = [np.mean([float(r[k]) for r in rows if int(r["n_corners"]) == c]) for c in cs]
        ins.plot(cs, m, "o", ms=3, label="ours")
        mt = [np.mean([float(r[k + "_touch"]) for r in rows if int(r["n_corners"]) == c]) for c in cs]
        ins.plot(cs, mt, "s", ms=3, mfc="none", label="ours, within a thickness")
        x = np.linspace(1, 4, 30)
        ins.plot(x, PAPER[k]["a"] * x ** PAPER[k]["b"], "k--", lw=1, label="paper")
        if k in fits:
            ins.plot(x, fits[k]["a"] * x ** fits[k]["b"], "C3-", lw=1, label="fit")
        ins.tick_params(labelsize=6)
        ins.set_xlabel("N_c", fontsize=6)
        ins.legend(fontsize=5)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tangle-gym entanglement", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 g, 0.5 s of vibration")
    ap.add_argument("--replicas", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="default", choices=["fast", "default", "reference"])
    ap.add_argument("--types", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="results/entanglement")
    add_pour_option(ap)
    add_report_only(ap, merge=True)
    a = ap.parse_args(argv)
    if a.replicas < 1 or any(not 1 <= t <= 64 for t in a.types):
        ap.error("--replicas must be >= 1 and --types in 1..64 (type 0 has no corners)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    mass, vib = (5.0, 0.5) if a.quick else (20.0, 10.0)
    ck = run_key(default_config(a.preset), settled=True)  # replicas of other physics are never reused on resume
    tasks = [dict(n_corners=c, mass_g=mass, replica=k, seed=a.seed + k, preset=a.preset, vibrate_time=vib,
                  pour_batch_drop=a.pour_batch_drop, config_key=ck) for c in a.types for k in range(a.replicas)]
    from functools import partial

    rows = collect(a, partial(replica, out_dir=str(out)), tasks, out / "entanglement.csv", TASK_FIELDS + RESULT_FIELDS,
                   workers=a.workers, label="entanglement")
    print(f"command: python -m tangle_gym.experiments.entanglement {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"raw results: {sources(a, out / 'entanglement.csv')} ({len(rows)} replicas, "
          f"{sum(int(r['healthy']) for r in rows)} healthy); time series: {out / 'entanglement_time.csv'}")
    report(rows, out, read_series(a, out / "entanglement.csv", "entanglement_time.csv"))
    report_flagged(rows, lambda good: report(good, out, plot=False), ["n_corners", "replica"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

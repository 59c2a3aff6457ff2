"""Hourglass escape: entanglement strength per grain type (paper 2.1.3, Fig. 2).

    python -m tangle_gym.experiments.escape [--quick] [--replicas 3] [--seed 0] [--preset default]
           [--ratios 2 2.5 3 3.5 4] [--workers 2] [--out results/escape]

Set-up (paper): grains poured into the upper chamber of an hourglass (both chambers 5 d_g wide,
funnel d_h = 2 .. 4 d_g), the funnel opened and the whole container vibrated for 10 s.  We count
the grains below the funnel over time, fit N_eg(t) linearly (R^2), pick per type the smallest
d_h with R^2 >= 0.95, and report the escape rate E.R. = N_eg / t and the flux
phi = 4 E.R. / (pi d_h^2) (d_h in mm) against the packing fraction of the poured pile.
Paper: E.R. = 32.95 e^(-0.61 N_c), phi = 1.13 P.F.^2.43, about 400 type-0 and 20 type-4
grains escaping in 10 s.  The amount poured is not given in the paper's main text: we pour
20 g of acrylic grains (the entanglement experiment's mass).

``--quick``: 5 g, 1 s, d_h = 2, 3, 4 d_g.  Outputs in ``--out``: ``escape.csv`` (one row per
replica), ``escape_time.csv`` (N_eg(t)), ``escape.png`` and the printed fits.
"""
from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import numpy as np

from ..geometry import GrainSpec
from ..world import default_config
from ..world.granular import hourglass_escape
from .fitting import compare_table, fit_exponential, fit_power, pyplot, save_figure
from .runner import add_pour_option, add_report_only, append_rows, checked_config, collect, read_rows, read_series
from .runner import pour_batch_drop as batch_drop
from .runner import report_flagged, run_key, same_runs, sources

PAPER = {"E.R.": {"a": 32.95, "b": -0.61}, "phi": {"a": 1.13, "b": 2.43}}
R2_MIN = 0.95
TASK_FIELDS = ["n_corners", "d_h_over_d_g", "mass_g", "replica", "seed", "preset", "vibrate_time", "pour_batch_drop",
               "config_key"]
SERIES_FIELDS = ["n_corners", "d_h_over_d_g", "mass_g", "replica", "seed", "preset", "pour_batch_drop", "config_key"]
RESULT_FIELDS = ["n_grains", "d_g_mm", "d_h_mm", "n_escaped", "escape_rate", "r2", "flux", "packing_fraction",
                 "healthy", "problems", "sim_s", "wall_s"]


def linear_r2(t, n) -> float:
    """R^2 of the least-squares line through (t, n); 1 for a perfect line, 0 when n is constant."""
    t, n = np.asarray(t, float), np.asarray(n, float)
    if len(t) < 3 or np.ptp(n) == 0:
        return 0.0
    fit = np.polyval(np.polyfit(t, n, 1), t)
    return float(1 - ((n - fit) ** 2).sum() / ((n - n.mean()) ** 2).sum())


def replica(n_corners, d_h_over_d_g, mass_g, replica, seed, preset, vibrate_time, pour_batch_drop="none",
            config_key=None, out_dir=None) -> dict:
    spec = GrainSpec(int(n_corners), material="acrylic")
    n = max(1, int(round(float(mass_g) / 1000 / spec.mass)))
    d_g = spec.diameter
    d_h = float(d_h_over_d_g) * d_g
    r = hourglass_escape(checked_config(preset, config_key, settled=True), [spec] * n, 5 * d_g, d_h, seed=int(seed),
                         vibrate_time=float(vibrate_time), pour_batch_drop=batch_drop(pour_batch_drop))
    T = float(r.t[-1])
    er = float(r.n_escaped[-1]) / T
    if out_dir is not None:
        task = dict(n_corners=n_corners, d_h_over_d_g=d_h_over_d_g, mass_g=mass_g, replica=replica, seed=seed,
                    preset=preset, pour_batch_drop=pour_batch_drop, config_key=config_key)
        append_rows(Path(out_dir) / "escape_time.csv", SERIES_FIELDS + ["t", "n_escaped"],
                    [dict(task, t=round(float(t), 4), n_escaped=int(c)) for t, c in zip(r.t, r.n_escaped)])
    d_h_mm = d_h * 1000
    return dict(n_grains=n, d_g_mm=round(d_g * 1000, 3), d_h_mm=round(d_h_mm, 3), n_escaped=int(r.n_escaped[-1]),
                escape_rate=round(er, 4), r2=round(linear_r2(r.t, r.n_escaped), 4),
                flux=round(4 * er / (np.pi * d_h_mm**2), 6), packing_fraction=round(r.packing_fraction, 5),
                healthy=int(r.health.ok), problems="; ".join(r.health.problems), sim_s=round(r.sim_time, 3),
                wall_s=round(r.wall_time, 2))


def select(rows) -> dict:
    """Per grain type: the smallest d_h / d_g whose mean R^2 >= 0.95 (else the largest tried)."""
    out = {}
    for c in sorted({int(r["n_corners"]) for r in rows}):
        ratios = sorted({float(r["d_h_over_d_g"]) for r in rows if int(r["n_corners"]) == c})
        r2 = {q: np.mean([float(r["r2"]) for r in rows if int(r["n_corners"]) == c
                          and float(r["d_h_over_d_g"]) == q]) for q in ratios}
        ok = [q for q in ratios if r2[q] >= R2_MIN]
        out[c] = (ok[0] if ok else ratios[-1], bool(ok), r2)
    return out


def report(rows, out: Path, series: list[dict] | None = None, plot: bool = True) -> dict:
    """Print the table and fits of ``rows`` and save the plot in ``out`` (unless ``plot`` is False);
    ``series``: the time series rows to plot (default: ``out``'s ``escape_time.csv``), matched to
    ``rows`` by their task columns."""
    sel = select(rows)
    print(f"\nR^2 of a linear fit of N_eg(t), mean over replicas; * = selected (smallest with R^2 >= {R2_MIN})")
    for c, (q, ok, r2) in sel.items():
        print(f"  type {c}: " + "  ".join(f"{'*' if k == q else ' '}{k:g} d_g: {v:.3f}" for k, v in r2.items())
              + ("" if ok else "   (none reached 0.95: largest used)"))
    print(f"\n{'type':>4} {'d_h/d_g':>7} {'escaped':>8} {'E.R. /s':>8} {'flux /s/mm2':>11} {'P.F.':>6}")
    pts = []
    for c, (q, _, _) in sel.items():
        rs = [r for r in rows if int(r["n_corners"]) == c and float(r["d_h_over_d_g"]) == q]
        m = {k: np.mean([float(r[k]) for r in rs]) for k in ("n_escaped", "escape_rate", "flux", "packing_fraction")}
        pts.append((c, m))
        print(f"{c:>4} {q:>7g} {m['n_escaped']:>8.1f} {m['escape_rate']:>8.2f} {m['flux']:>11.5f} "
              f"{m['packing_fraction']:>6.3f}")
    fits = {}
    cs = np.array([p[0] for p in pts], float)
    er = np.array([p[1]["escape_rate"] for p in pts])
    if len(cs) >= 2 and np.all(er > 0):
        a, b = fit_exponential(cs, er)
        fits["E.R."] = {"a": a, "b": b}
        print()
        print(compare_table("E.R. = a exp(b N_c)", fits["E.R."], PAPER["E.R."]))
    pf = np.array([p[1]["packing_fraction"] for p in pts])
    fl = np.array([p[1]["flux"] for p in pts])
    if len(cs) >= 2 and np.all(fl > 0) and np.all(pf > 0):
        a, b = fit_power(pf, fl)
        fits["phi"] = {"a": a, "b": b}
        print()
        print(compare_table("phi = a P.F.^b", fits["phi"], PAPER["phi"]))
    if plot:
        series = same_runs(read_rows(out / "escape_time.csv") if series is None else series, rows, SERIES_FIELDS)
        _plot(rows, series, sel, pts, fits, out / "escape.png")
    return fits


def _plot(rows, series, sel, pts, fits, path):
    plt = pyplot()
    if plt is None:
        return
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.4))
    for c, (q, _, r2) in sel.items():
        ax[0].plot(list(r2), list(r2.values()), "o-", label=f"type {c}")
        s = [r for r in series if int(r["n_corners"]) == c and float(r["d_h_over_d_g"]) == q and r["replica"] == "0"]
        ax[1].plot([float(r["t"]) for r in s], [int(r["n_escaped"]) for r in s], label=f"type {c}, d_h={q:g} d_g")
    ax[0].axhline(R2_MIN, color="k", ls=":", lw=1)
    ax[0].set_xlabel("d_h / d_g")
    ax[0].set_ylabel("R^2 of linear N_eg(t)")
    ax[1].set_xlabel("time after opening (s)")
    ax[1].set_ylabel("escaped grains N_eg")
    cs = np.array([p[0] for p in pts], float)
    ax[2].plot(cs, [p[1]["escape_rate"] for p in pts], "o", label="ours")
    x = np.linspace(0, 4, 40)
    ax[2].plot(x, PAPER["E.R."]["a"] * np.exp(PAPER["E.R."]["b"] * x), "k--", label="paper")
    if "E.R." in fits:
        ax[2].plot(x, fits["E.R."]["a"] * np.exp(fits["E.R."]["b"] * x), "C3-", lw=1, label="fit")
    ax[2].set_xlabel("N_c")
    ax[2].set_ylabel("escape rate (grains/s)")
    pf = np.array([p[1]["packing_fraction"] for p in pts])
    ax[3].plot(pf, [p[1]["flux"] for p in pts], "o", label="ours")
    xp = np.linspace(max(pf.min(), 1e-3) * 0.8, pf.max() * 1.2, 40) if len(pf) else np.linspace(0.05, 0.4, 40)
    ax[3].plot(xp, PAPER["phi"]["a"] * xp ** PAPER["phi"]["b"], "k--", label="paper")
    if "phi" in fits:
        ax[3].plot(xp, fits["phi"]["a"] * xp ** fits["phi"]["b"], "C3-", lw=1, label="fit")
    ax[3].set_xlabel("packing fraction")
    ax[3].set_ylabel("flux (grains / s / mm^2)")
    for a in ax:
        a.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tangle-gym escape", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 g, 1 s, d_h = 2, 3, 4 d_g")
    ap.add_argument("--replicas", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="default", choices=["fast", "default", "reference"])
    ap.add_argument("--types", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--ratios", nargs="+", type=float, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="results/escape")
    add_pour_option(ap)
    add_report_only(ap, merge=True)
    a = ap.parse_args(argv)
    ratios = a.ratios or ([2, 3, 4] if a.quick else [2, 2.5, 3, 3.5, 4])
    if a.replicas < 1 or any(not 1 < q < 5 for q in ratios):
        ap.error("--replicas must be >= 1 and the funnel ratios inside (1, 5) (the chambers are 5 d_g wide)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    mass, vib = (5.0, 1.0) if a.quick else (20.0, 10.0)
    ck = run_key(default_config(a.preset), settled=True)  # replicas of other physics are never reused on resume
    tasks = [dict(n_corners=c, d_h_over_d_g=q, mass_g=mass, replica=k, seed=a.seed + k, preset=a.preset,
                  vibrate_time=vib, pour_batch_drop=a.pour_batch_drop, config_key=ck)
             for c in a.types for q in ratios for k in range(a.replicas)]
    rows = collect(a, partial(replica, out_dir=str(out)), tasks, out / "escape.csv", TASK_FIELDS + RESULT_FIELDS,
                   workers=a.workers, label="escape")
    print(f"command: python -m tangle_gym.experiments.escape {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"raw results: {sources(a, out / 'escape.csv')} ({len(rows)} replicas, {sum(int(r['healthy']) for r in rows)} healthy)")
    report(rows, out, read_series(a, out / "escape.csv", "escape_time.csv"))
    report_flagged(rows, lambda good: report(good, out, plot=False), ["n_corners", "d_h_over_d_g", "replica"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

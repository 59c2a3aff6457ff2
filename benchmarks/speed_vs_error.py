"""Speed against error: vary one fidelity knob at a time from the `reference` preset.

Run (full: >= 20 episodes per setting; a few hours on 2 cores):

  python benchmarks/speed_vs_error.py [--episodes 20] [--piles 4] [--nt 20] [--ng 20]
        [--target-type spiky] [--settings all] [--out benchmarks/results/speed_vs_error.csv]
        [--plot docs/img/speed_vs_error.png]

For each setting (a named change to `reference`, and the `fast` and `default` presets
themselves) it measures:

* wall time per pick episode (median; the pile is cached and its cost listed apart);
* the mean picking ratio over the same episodes as `reference` (episode e: pile seed
  e % piles, pick seed e) with a 95 % confidence interval, and its difference to
  `reference` with a 95 % interval (Welch);
* the strands above the rim that the clear count leaves out as still on the pile (each row's
  ``n_on_pile``; the table's "left on pile" is K of the R strands the rim rule would count);
* deterministic measures: the largest contact penetration (as a fraction of the two
  geoms' half-thicknesses, 1 = centre lines meet), the energy gained by a settled pile
  left alone (as the equivalent lift of the pile, m), and the sag error of a clamped
  strand against the exact elastica (non-spiky and spiky, m).

Every episode is appended to the CSV, so a stopped run resumes; the summary table and the
plot (wall time against |ratio error|, Pareto front drawn, presets marked) are made from
the CSV.  ``--deterministic-only`` measures only the deterministic columns (minutes).  Packing fraction is reported by the packing experiment (issue 6), not here.

Wall times are only comparable within one run (these machines are shared and noisy), and a sweep
resumed over several sessions mixes loads.  ``--retime CSV`` takes the pick times of every setting
found there (a few episodes of some settings, ``reference`` among them, re-run in one run into
that CSV with ``--out``) instead of the main CSV's; a re-run episode must pick what the main CSV
says it picked (the picks are deterministic), and the table marks the re-timed settings.
"""
from __future__ import annotations

import argparse
import dataclasses as dc
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import left_on_pile  # noqa: E402

from tangle_gym.experiments.fitting import mean_ci, save_figure, welch_diff  # noqa: E402
from tangle_gym.experiments.runner import append_rows, read_rows  # noqa: E402
from tangle_gym.geometry import GrainSpec  # noqa: E402
from tangle_gym.world import PickParams, World, default_config  # noqa: E402
from tangle_gym.world.validation import cantilever_sag, settling_energy_gain  # noqa: E402


def _settings() -> dict:
    """name -> WorldConfig: one knob changed from reference, plus the presets."""
    ref = default_config("reference")
    fast, default = default_config("fast"), default_config("default")

    def S(**kw):
        return ref.replace(solver=dc.replace(ref.solver, **kw))

    def T(**kw):
        return ref.replace(targets=dc.replace(ref.targets, **kw))

    return {
        "reference": ref,
        "timestep=1ms": S(timestep=0.001),
        "iterations=30": S(iterations=30),
        "iterations=20": S(iterations=20),
        "iterations=10": S(iterations=10),
        "iterations=6": S(iterations=6),
        "cone=pyramidal": S(cone="pyramidal"),
        "solref=4ms": S(solref=(0.004, 1.0)),
        # these four, as recorded before session 30, also thin the spikes (one pair a link: 20 / N
        # of reference's pairs); the "spikes 5 mm" ones below change the strand's resolution only
        "links=10": T(n_links=10, spike_spacing=None),
        "links=8": T(n_links=8, spike_spacing=None),
        "links=5": T(n_links=5, spike_spacing=None),
        "spikes every 2nd link": T(spike_every=2, spike_spacing=None),
        "links=10, spikes 5 mm": T(n_links=10, spike_spacing=0.005),
        "links=8, spikes 5 mm": T(n_links=8, spike_spacing=0.005),
        "links=5, spikes 5 mm": T(n_links=5, spike_spacing=0.005),
        "armature=1e-9": T(armature=1e-9),
        "no contact filter": S(contact_filter=False),
        "sleep on": S(sleep=True),
        "default durations": ref.replace(protocol=default.protocol),
        "fast durations": ref.replace(protocol=fast.protocol),
        "preset fast": fast,
        "preset default": default,
    }


#: every row names its scene and its physics (``config_key``): a resumed run or a report uses only the
#: rows of the scene, episodes and physics asked for, never those of another ``--nt`` or ``--piles``
SCENE = ["n_targets", "n_grains", "grain_type", "target_type"]
FIELDS = ["setting", "config_key"] + SCENE + ["pile_seed", "pick_seed", "n_picked", "picking_ratio", "pick_wall_s",
                                              "pile_wall_s", "healthy", "max_penetration_ratio", "problems",
                                              "n_on_pile"]
#: the columns a report needs: rows written before session 37 lack ``n_on_pile`` (the strands above the
#: rim that the clear count leaves out as still on the pile), and report "n/a" for it
REQUIRED = FIELDS[:-1]
#: the deterministic measures depend on the physics and (the energy gain's pile) on N_t and the target type
DET_FIELDS = ["setting", "config_key", "n_targets", "target_type", "sag_error_nonspiky_m", "sag_error_spiky_m",
              "energy_gain_lift_m", "energy_drift_J"]


def _scene(args) -> dict:
    return dict(n_targets=str(args.nt), n_grains=str(args.ng), grain_type=str(args.grain_type),
                target_type=args.target_type)


def _rows_of(path, fields) -> list[dict]:
    rows = read_rows(path)
    if rows and not set(fields) <= set(rows[0]):
        raise SystemExit(f"{path} lacks the columns {sorted(set(fields) - set(rows[0]))} (written before session 12): "
                         "its rows cannot be matched to their scene and physics; move it away or give another --out")
    return rows


def _is_current(r, keys) -> bool:
    """The row's setting is known and its physics is that setting's now (``keys``: setting -> config key)."""
    return keys.get(r["setting"]) == r["config_key"]


def _current_picks(path, settings, args) -> list[dict]:
    """The pick rows of the current physics, this scene and the planned episodes (pile e % piles, seed e)."""
    keys = {n: c.key(target_type=args.target_type) for n, c in settings.items()}
    scene, plan = _scene(args), {(str(e % args.piles), str(e)) for e in range(args.episodes)}
    return [r for r in _rows_of(path, REQUIRED) if _is_current(r, keys) and all(r[k] == v for k, v in scene.items())
            and (r["pile_seed"], r["pick_seed"]) in plan]


def _current_det(path, settings, args) -> dict:
    """setting -> its deterministic row of the current physics and this N_t and target type."""
    keys = {n: c.key() for n, c in settings.items()}
    return {r["setting"]: r for r in _rows_of(path, DET_FIELDS) if _is_current(r, keys)
            and r["n_targets"] == str(args.nt) and r["target_type"] == args.target_type}


def _retimed(args, settings, rows) -> dict:
    """setting -> its pick times (s) in ``--retime`` (its current rows of this scene and plan), after
    checking that every re-run episode picked what ``rows`` (the main CSV's) say; {} without it."""
    if not getattr(args, "retime", None):
        return {}
    again = _current_picks(Path(args.retime), settings, args)
    if not any(r["setting"] == "reference" for r in again):
        raise SystemExit(f"--retime {args.retime}: no reference episode of this physics and scene to time against")
    picked = {(r["setting"], r["pick_seed"]): r["n_picked"] for r in rows}
    out = {}
    for r in again:
        k = (r["setting"], r["pick_seed"])
        if k in picked and picked[k] != r["n_picked"]:
            raise SystemExit(f"--retime {args.retime}: {k[0]} episode {k[1]} picked {r['n_picked']} there and "
                             f"{picked[k]} in {args.out}: not the same episodes")
        out.setdefault(r["setting"], []).append(float(r["pick_wall_s"]))
    return out


def _pareto(points, tol: float = 1e-9):
    """Indices of the points not beaten in both time and error (lower is better).  Values within
    ``tol`` of each other are a tie: mean ratios of the same number of strands differ by float
    rounding only (0.080 - 0.075 and 0.070 - 0.075 are 0.005 and 0.00499999...), and a faster point
    with the same error beats a slower one."""
    keep = []
    for i, (t, e) in enumerate(points):
        if not any(t2 <= t + tol and e2 <= e + tol and (t2 < t - tol or e2 < e - tol) for t2, e2 in points):
            keep.append(i)
    return keep


def abs_error_bars(diff, ci):
    """The 95 % interval of ``diff`` (``diff`` +- ``ci``) carried onto ``|diff|``, as matplotlib's
    asymmetric ``yerr`` pair ``(below, above)``: the bar ends at 0 where the interval holds 0,
    never below it."""
    d = abs(float(diff))
    return [[min(float(ci), d)], [float(ci)]]


def plain_log_x(ax):
    """A log x axis labelled 2, 5, 10, 20 (matplotlib's default writes 2x10^0)."""
    import matplotlib.ticker

    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}" if f"{v:g}"[0] in "25" else ""))


def run(args):
    settings = _settings()
    names = list(settings) if args.settings == ["all"] else args.settings
    unknown = set(names) - set(settings)
    if unknown:
        raise SystemExit(f"unknown settings {sorted(unknown)}; known: {list(settings)}")
    if "reference" not in names:
        names = ["reference"] + names
    out, det_out = Path(args.out), Path(args.out).with_name(Path(args.out).stem + "_deterministic.csv")
    # a row counts only for the physics it was measured with (a setting's config may change)
    done = {(r["setting"], r["pick_seed"]) for r in _current_picks(out, settings, args)}
    det_done = set(_current_det(det_out, settings, args))
    for name in names:
        cfg = settings[name]
        world = World(cfg, cache_dir=args.cache_dir)
        if name not in det_done:
            sag = {tt: cantilever_sag(cfg, tt).max_error for tt in ("non-spiky", "spiky")}
            en = settling_energy_gain(cfg, world.pile(0, args.target_type, args.nt))
            append_rows(det_out, DET_FIELDS, [dict(setting=name, config_key=cfg.key(), n_targets=args.nt,
                                                   target_type=args.target_type,
                                                   sag_error_nonspiky_m=f"{sag['non-spiky']:.5f}",
                                                   sag_error_spiky_m=f"{sag['spiky']:.5f}",
                                                   energy_gain_lift_m=f"{en['gain_lift']:.3e}",
                                                   energy_drift_J=f"{en['drift']:.3e}")])
        for e in range(0 if args.deterministic_only else args.episodes):
            if (name, str(e)) in done:
                continue
            pile = world.pile(e % args.piles, args.target_type, args.nt)
            res = world.pick(pile, PickParams(GrainSpec(args.grain_type), grain_count=args.ng), seed=e)
            row = dict(setting=name, config_key=cfg.key(target_type=args.target_type), **_scene(args),
                       pile_seed=e % args.piles, pick_seed=e,
                       n_picked=res.n_picked, picking_ratio=res.picking_ratio, pick_wall_s=round(res.wall_time, 3),
                       pile_wall_s=round(pile.wall_time, 3), healthy=int(res.health.ok and pile.health.ok),
                       max_penetration_ratio=round(max(p.max_penetration_ratio for p in res.health.phases), 3),
                       problems="; ".join(pile.health.problems + res.health.problems), n_on_pile=res.n_on_pile)
            append_rows(out, FIELDS, [row])
            print(f"  {name}: episode {e} picked {res.n_picked}/{args.nt} (on the pile {res.n_on_pile}) in "
                  f"{res.wall_time:.1f} s", file=sys.stderr, flush=True)
    report(args, names)


def report(args, names):
    out = Path(args.out)
    settings = _settings()
    rows = _current_picks(out, settings, args)
    det = _current_det(out.with_name(out.stem + "_deterministic.csv"), settings, args)
    by = {n: [r for r in rows if r["setting"] == n] for n in names}
    ref = np.array([float(r["picking_ratio"]) for r in by.get("reference", [])])
    times = {n: [float(r["pick_wall_s"]) for r in by[n]] for n in names}
    retimed = _retimed(args, settings, rows)
    times.update({n: t for n, t in retimed.items() if n in times})
    print(f"command: python benchmarks/speed_vs_error.py {' '.join(sys.argv[1:])}")
    print(f"scene: N_t={args.nt} {args.target_type}, N_g={args.ng} type {args.grain_type}; episode e: pile e % "
          f"{args.piles}, pick seed e")
    hdr = (f"{'setting':>22} {'n':>3} {'pick s':>7} {'x ref':>6} {'ratio':>6} {'+-95%':>6} {'diff':>7} {'+-95%':>6} "
           f"{'pen':>5} {'sag ns mm':>9} {'sag sp mm':>9} {'E lift m':>9} {'ok':>5} {'left on pile':>12}")
    print(hdr)
    if retimed:
        print(f"pick s of the settings marked *: re-timed in {args.retime} "
              f"({', '.join(f'{n}: {len(t)}' for n, t in retimed.items())} episodes)")
    t_ref = statistics.median(times["reference"]) if times.get("reference") else float("nan")
    summary = []
    for n in names:
        rs = by[n]
        if not rs:
            dd = det.get(n)
            if dd:  # deterministic measures only
                print(f"{n:>22} {0:>3} {'-':>7} {'-':>6} {'-':>6} {'-':>6} {'-':>7} {'-':>6} {'-':>5} "
                      f"{float(dd['sag_error_nonspiky_m']) * 1000:>9.2f} {float(dd['sag_error_spiky_m']) * 1000:>9.2f} "
                      f"{float(dd['energy_gain_lift_m']):>9.1e} {'-':>5}")
            continue
        x = np.array([float(r["picking_ratio"]) for r in rs])
        t = statistics.median(times[n])
        ci = mean_ci(x)
        d, dh = welch_diff(x, ref) if n != "reference" and len(x) > 1 and len(ref) > 1 else (0.0, 0.0)
        pen = max(float(r["max_penetration_ratio"]) for r in rs)
        ok = sum(int(r["healthy"]) for r in rs)
        dd = det.get(n, {})
        sag_n = float(dd.get("sag_error_nonspiky_m", "nan")) * 1000
        sag_s = float(dd.get("sag_error_spiky_m", "nan")) * 1000
        el = float(dd.get("energy_gain_lift_m", "nan"))
        label = n + ("*" if n in retimed else "")
        left = left_on_pile(rs)
        print(f"{label:>22} {len(x):>3} {t:>7.2f} {t_ref / t:>6.1f} {x.mean():>6.3f} {ci:>6.3f} {d:>+7.3f} {dh:>6.3f} "
              f"{pen:>5.2f} {sag_n:>9.2f} {sag_s:>9.2f} {el:>9.1e} {ok:>2}/{len(x)} {left:>12}")
        summary.append(dict(setting=n, n=len(x), pick_s=t, retimed=n in retimed, ratio=x.mean(), ci=ci, diff=d,
                            diff_ci=dh, pen=pen, sag_nonspiky_m=sag_n / 1000, sag_spiky_m=sag_s / 1000,
                            energy_lift_m=el, healthy=ok, left_on_pile=left))
    Path(args.out).with_suffix(".json").write_text(json.dumps(summary, indent=1))
    if args.plot and summary:
        _plot(summary, args.plot)


def _plot(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [(s["pick_s"], abs(s["diff"])) for s in summary]
    front = _pareto(pts)
    # points numbered, with the key beside the axes: 19 settings' names overlapped however they were staggered
    fig, (ax, key) = plt.subplots(1, 2, figsize=(9, 4.8), gridspec_kw=dict(width_ratios=[3.2, 1]))
    lines = []
    for i, s in enumerate(summary):
        preset = s["setting"].startswith("preset") or s["setting"] == "reference"
        ax.errorbar(s["pick_s"], abs(s["diff"]), yerr=abs_error_bars(s["diff"], s["diff_ci"]), fmt="s" if preset else "o",
                    color="C3" if preset else ("C0" if i in front else "0.6"), ms=7 if preset else 5, capsize=2)
        ax.annotate(str(i + 1), (s["pick_s"], abs(s["diff"])), fontsize=7, xytext=(3, 3 - 8 * (i % 2)),
                    textcoords="offset points")
        lines.append(f"{i + 1:>2}  {s['setting']}{'*' if s.get('retimed') else ''}{'  (front)' if i in front else ''}")
    key.axis("off")
    key.text(0, 1, "\n".join(lines), va="top", ha="left", fontsize=7, family="monospace", transform=key.transAxes)
    f = sorted((pts[i] for i in front))
    ax.plot([p[0] for p in f], [p[1] for p in f], "C0--", lw=1, label="Pareto front")
    plain_log_x(ax)
    ax.set_xlabel("wall time per pick episode (s, median)"
                  + ("; *: re-timed together in one run" if any(s.get("retimed") for s in summary) else ""))
    ax.set_ylabel("|mean picking ratio - reference| (95 % CI bars, cut at 0)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Speed against error, one knob at a time from `reference` (squares: presets)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--piles", type=int, default=4)
    ap.add_argument("--nt", type=int, default=20)
    ap.add_argument("--ng", type=int, default=20)
    ap.add_argument("--grain-type", type=int, default=4)
    ap.add_argument("--target-type", default="spiky")
    ap.add_argument("--settings", nargs="+", default=["all"])
    ap.add_argument("--out", default="benchmarks/results/speed_vs_error.csv")
    ap.add_argument("--plot", default="docs/img/speed_vs_error.png")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--report-only", action="store_true", help="only print the table and plot from the CSV")
    ap.add_argument("--retime", default=None, metavar="CSV",
                    help="take the pick times of the settings in CSV (re-run there in one run, reference among "
                         "them) instead of --out's; their picks must match")
    ap.add_argument("--deterministic-only", action="store_true",
                    help="only the deterministic measures (sag, energy gain on a pile of --nt targets), no picks")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.report_only:
        out = Path(args.out)
        names = list(dict.fromkeys([r["setting"] for r in read_rows(out)]
                                   + [r["setting"] for r in read_rows(out.with_name(out.stem + "_deterministic.csv"))]))
        report(args, names)
    else:
        run(args)
    print(f"wall time of this run: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

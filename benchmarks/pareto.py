"""Speed against picking-ratio error of presets and their one-knob variants, with the Pareto front.

    python benchmarks/pareto.py [--accuracy benchmarks/results/accuracy.csv [more.csv ...]]
                                [--speed benchmarks/results/speed_pareto.csv] [--plot docs/img/pareto.png]

Joins two measurements made by ``bench_world.py`` for the same preset labels (``default``,
``default:solver.iterations=20``, ...; rows are matched on the hash of the label's current
physics, so rows of older physics are ignored, and rows of the same physics under another label,
a probe that a preset adopted, count: see ``_current``):

* the error: mean picking ratio minus ``reference``'s over the same episodes, with its 95 %
  Welch interval, from ``bench_world.py accuracy`` (20 episodes each);
* the cost: median wall time of a pick, from ``bench_world.py speed`` with all labels in **one
  run** (so that the timings share the machine's load), e.g.

      python benchmarks/bench_world.py speed --presets reference default default:solver.iterations=10 \\
          fast --types 4 --seeds 2 --target-type spiky --out benchmarks/results/speed_pareto.csv

Prints the table (with the ratio of each time to ``default``'s) and draws |error| against time,
the Pareto front (no other point both faster and more accurate) joined, presets as squares.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402
from speed_vs_error import _pareto, abs_error_bars, plain_log_x  # noqa: E402

from tangle_gym.experiments.fitting import save_figure, welch_diff  # noqa: E402
from tangle_gym.experiments.runner import read_rows  # noqa: E402

PRESETS = ("fast", "default", "reference")


def _current(rows, label, kind):
    """The rows of ``kind`` whose physics is ``label``'s current physics.  A row counts when its
    ``config_key`` is the key of ``label``'s config under the row's own preset name: the key hashes
    the name, so a probe's rows (``default:targets.spike_spacing=0.005``) count for a preset whose
    config is now the probe's but for its name (``default`` since session 30), and rows of a
    preset's older physics count for the probe that restores it (``default``'s rows of before
    session 30 for ``default:targets.spike_spacing=None``), never for the preset itself."""
    cfg = preset_config(label)
    keys = {}

    def key(r):
        k = (r["preset"], r.get("target_type"))
        if k not in keys:
            keys[k] = cfg.replace(preset=r["preset"]).key(target_type=r.get("target_type"))
        return keys[k]

    return [r for r in rows if r["kind"] == kind and r["config_key"] == key(r)]


#: the columns that name an accuracy episode (rows without them, e.g. hand-made ones, are one episode each)
EPISODE = ("n_targets", "n_grains", "grain_type", "target_type", "pile_seed", "pick_seed")


def _episode(r, i):
    return tuple(r[k] for k in EPISODE) if all(k in r for k in EPISODE) else ("row", i)


def summarise(acc_rows, speed_rows) -> list[dict]:
    """One dict per label of the speed CSV with accuracy rows: the error against ``reference`` over
    the episodes that ``reference`` and every such label have all run (an accuracy CSV can hold two
    designs, e.g. 20 episodes on 4 piles and 32 on 8, and the labels must be compared on the same
    episodes), and the median pick time."""
    labels = list(dict.fromkeys(r["preset"] for r in speed_rows))
    per = {}
    for lb in dict.fromkeys(["reference"] + labels):
        per[lb] = {}
        for i, r in enumerate(_current(acc_rows, lb, "accuracy")):
            e, v = _episode(r, i), float(r["picking_ratio"])
            if per[lb].get(e, v) != v:  # the same physics and seeds twice (e.g. two joined CSVs) must agree
                raise SystemExit(f"{lb}: episode {e} has two picking ratios ({per[lb][e]} and {v}) in the "
                                 "accuracy rows of its physics: rows of different runs mixed up?")
            per[lb][e] = v
    if len(per["reference"]) < 2:
        raise SystemExit("no current reference rows in the accuracy CSV: run bench_world.py accuracy first")
    timed = {lb: [float(r["pick_wall_s"]) for r in _current(speed_rows, lb, "speed")] for lb in labels}
    kept = []
    for lb in labels:
        shared = len(per[lb].keys() & per["reference"].keys())
        if timed[lb] and shared >= 2:
            kept.append(lb)
        else:
            print(f"  skipped {lb}: {len(per[lb])} accuracy rows ({shared} episodes shared with reference), "
                  f"{len(timed[lb])} speed rows", file=sys.stderr)
    labels = kept
    if not labels:
        raise SystemExit("no label of the speed CSV has both current speed rows and accuracy episodes shared "
                         "with reference (their physics must be current: rows carry their config_key)")
    common = set(per["reference"]).intersection(*(per[lb] for lb in labels))
    if len(common) < 2:
        raise SystemExit(f"the labels {labels} and reference share {len(common)} accuracy episodes: run the "
                         "same episodes (bench_world.py accuracy --episodes N --piles P) for each")
    left = {lb: len(per[lb]) - len(common) for lb in dict.fromkeys(["reference"] + labels)
            if len(per[lb]) > len(common)}
    if left:
        print(f"  compared on the {len(common)} episodes every label ran; left out: "
              + ", ".join(f"{lb} {n}" for lb, n in left.items()), file=sys.stderr)
    ref = np.array([per["reference"][e] for e in sorted(common)])
    out = []
    for label in labels:
        acc = np.array([per[label][e] for e in sorted(common)])
        sp = timed[label]
        d, half = (0.0, 0.0) if label == "reference" else welch_diff(acc, ref)
        out.append(dict(label=label, n=len(acc), ratio=float(acc.mean()), diff=d, ci=half,
                        pick_s=statistics.median(sp), n_speed=len(sp)))
    return out


def report(summary, plot=None):
    t_def = next((s["pick_s"] for s in summary if s["label"] == "default"), None)
    front = set(_pareto([(s["pick_s"], abs(s["diff"])) for s in summary]))
    print(f"{'setting':<40}{'n':>4}{'ratio':>8}{'diff to ref':>12}{'95% CI':>8}{'pick s':>9}{'x default':>10}{'front':>7}")
    for i, s in enumerate(summary):
        rel = f"{s['pick_s'] / t_def:.2f}" if t_def else ""
        print(f"{s['label']:<40}{s['n']:>4}{s['ratio']:>8.3f}{s['diff']:>+12.3f}{s['ci']:>8.3f}{s['pick_s']:>9.1f}"
              f"{rel:>10}{'yes' if i in front else '':>7}")
    if plot:
        from tangle_gym.experiments.fitting import pyplot

        plt = pyplot()
        if plt is None:
            return
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        f = sorted((summary[i]["pick_s"], abs(summary[i]["diff"])) for i in front)
        ax.plot([p[0] for p in f], [p[1] for p in f], "-", color="C0", lw=1, label="Pareto front")
        for i, s in enumerate(summary):
            preset = s["label"] in PRESETS
            ax.errorbar(s["pick_s"], abs(s["diff"]), yerr=abs_error_bars(s["diff"], s["ci"]), fmt="s" if preset else "o", capsize=2,
                        color="C3" if preset else ("C0" if i in front else "0.5"), ms=7 if preset else 5)
            ax.annotate(s["label"].replace("solver.", ""), (s["pick_s"], abs(s["diff"])), fontsize=6,
                        xytext=(4, 3), textcoords="offset points")
        ax.axhline(0.05, color="k", ls=":", lw=1, label="goal: within 0.05 of reference")
        plain_log_x(ax)
        ax.set_xlabel("wall time per pick (s, median, one run)")
        ax.set_ylabel("|mean picking ratio - reference's| (95 % CI, cut at 0)")
        ax.set_title("Presets (squares) and one-knob variants, 50 spiky / 50 type-4", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, plot)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--accuracy", nargs="+", default=["benchmarks/results/accuracy.csv"],
                    help="one or more accuracy CSVs (their rows are joined)")
    ap.add_argument("--speed", default="benchmarks/results/speed_pareto.csv")
    ap.add_argument("--plot", default="docs/img/pareto.png")
    a = ap.parse_args(argv)
    for f in (*a.accuracy, a.speed):
        if not Path(f).exists():
            raise SystemExit(f"{f}: no such file")
    report(summarise([r for f in a.accuracy for r in read_rows(f)], read_rows(a.speed)), a.plot)


if __name__ == "__main__":
    main()

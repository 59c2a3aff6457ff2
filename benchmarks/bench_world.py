"""Benchmark of the world: speed of a pick per preset, and accuracy of the presets against `reference`.

Two sub-commands (both print a table and append every episode to a CSV, so an interrupted run
resumes where it stopped; the CSV is the raw data behind docs/performance.md):

  python benchmarks/bench_world.py speed [--sizes 50,50 100,100] [--presets naive fast default reference]
                                         [--types 0 4] [--seeds 3] [--target-type non-spiky]
                                         [--out benchmarks/results/speed.csv]

      Wall time per pick episode and per simulated second for each (targets, grains), preset
      and grain type.  The cached presets pick on settled piles from the pile cache (its one-off
      cost is listed apart); the `naive` preset is the same scene built without the speed work
      (every contact, MuJoCo's default 100 iterations and pyramidal cone, the free fall
      simulated) and pays for its pile every episode (no pile cache), as a naive build would.
      Speed-ups are medians measured in the same run.  With several sizes it also fits the
      cost growth exponent k of episode wall time ~ (N_t + N_g)^k.  ``--constant-density``
      widens the container with the counts (diameter 100 mm x sqrt((N_t + N_g) / 100), each size
      a ``container.diameter`` variant of its preset), so that the pile keeps the depth and
      contact density of 50/50: the cost growth of the engine, not of a denser experiment.

  python benchmarks/bench_world.py accuracy [--presets fast default reference] [--episodes 20]
                                            [--piles 4] [--nt 50] [--ng 50] [--grain-type 4]
                                            [--target-type non-spiky] [--out benchmarks/results/accuracy.csv]

      Mean picking ratio of each preset over the same episodes (episode e uses pile seed
      e % piles and pick seed e), with a 95 % confidence interval (t distribution), and the
      difference to `reference` with its 95 % interval (Welch).  With a pile cache
      (``--cache-dir`` or ``$TANGLE_GYM_CACHE``) it also judges every cached pile of the plan
      again (a pile file written before a health check existed is judged on load) and prints
      the table again without the unhealthy picks and the picks on piles flagged now: a row's
      ``healthy`` is its pile's and pick's health when the row was written.

  Rows count picks by the presets' rule (``ProtocolConfig.pick_rule``, ``"clear"`` since session
  35); ``n_on_pile`` is the number of strands above the rim that it leaves out because they still
  touch the pile.  Rows written before session 35 lack the column and carry the old keys.

  Both take ``--report-only``: run nothing and print the table of the planned episodes already
  in ``--out`` (saying how many are missing).

  A preset may carry changes, to probe one knob on the same episodes:
  ``default:solver.iterations=20`` or ``fast:solver.iterations=20,targets.n_links=10``
  (section.field=value, values parsed as Python literals); the row's preset column holds the
  whole string and its config_key the changed physics.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses as dc
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from tangle_gym.experiments.fitting import mean_ci, welch_diff
from tangle_gym.experiments.runner import append_rows, read_rows
from tangle_gym.geometry import GrainSpec
from tangle_gym.world import PickParams, World, WorldConfig, default_config
from tangle_gym.world.protocol import make_pile, pick

FIELDS = ["kind", "preset", "config_key", "n_targets", "n_grains", "grain_type", "target_type", "pile_seed", "pick_seed",
          "n_picked", "picking_ratio", "grains_lifted", "pick_wall_s", "pile_wall_s", "episode_wall_s", "sim_s",
          "healthy", "max_penetration_ratio", "problems", "n_on_pile"]


def preset_config(name: str) -> WorldConfig:
    """``"default"`` or ``"default:solver.iterations=20,targets.n_links=10"`` -> its WorldConfig
    (``preset`` set to the whole string, so rows and caches of a variant never mix with the preset's)."""
    base, _, changes = name.partition(":")
    cfg = default_config(base)
    for change in filter(None, changes.split(",")):
        path, eq, value = change.partition("=")
        section, dot, fld = path.strip().partition(".")
        if not eq or not dot or not hasattr(cfg, section) or not hasattr(getattr(cfg, section), fld):
            raise SystemExit(f"bad preset change {change!r} in {name!r}: use section.field=value, "
                             f"e.g. solver.iterations=20")
        try:
            v = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            v = value.strip()
        cfg = cfg.replace(**{section: dc.replace(getattr(cfg, section), **{fld: v})})
    return cfg.replace(preset=name) if changes else cfg


def _key(r: dict) -> tuple:
    # config_key: a hash of every physical constant of the preset; rows of older physics are not reused
    return tuple(str(r.get(k, "")) for k in ("kind", "preset", "config_key", "n_targets", "n_grains", "grain_type",
                                             "target_type", "pile_seed", "pick_seed"))


def run_episode(kind, world: World, nt, ng, grain_type, target_type, pile_seed, pick_seed) -> dict:
    """One episode; the naive preset generates its pile uncached, the others use the world's cache."""
    params = PickParams(GrainSpec(grain_type), grain_count=ng)
    if world.cfg.preset.split(":")[0] == "naive":
        t0 = time.perf_counter()
        pile = make_pile(world.cfg, nt, target_type, pile_seed)
        res = pick(world.cfg, pile, params, seed=pick_seed)
        pile_wall, episode = pile.wall_time, time.perf_counter() - t0
    else:
        pile = world.pile(pile_seed, target_type, nt)
        res = world.pick(pile, params, seed=pick_seed)
        pile_wall, episode = pile.wall_time, res.wall_time
    return dict(kind=kind, preset=world.cfg.preset, config_key=world.cfg.key(target_type=target_type),
                n_targets=nt, n_grains=ng, grain_type=grain_type,
                target_type=target_type, pile_seed=pile_seed, pick_seed=pick_seed, n_picked=res.n_picked,
                picking_ratio=res.picking_ratio, grains_lifted=res.grains_lifted, pick_wall_s=round(res.wall_time, 3),
                pile_wall_s=round(pile_wall, 3), episode_wall_s=round(episode, 3), sim_s=round(res.sim_time, 4),
                healthy=int(res.health.ok and pile.health.ok),
                max_penetration_ratio=round(max((p.max_penetration_ratio for p in res.health.phases), default=0), 3),
                problems="; ".join(pile.health.problems + res.health.problems), n_on_pile=res.n_on_pile)


def _episodes(args, kind, plan):
    """Run the planned episodes (skipping those already in the CSV); return all rows of this plan.
    With ``--report-only`` nothing runs: the rows of the plan already in the CSV."""
    out = Path(args.out)
    done = {_key(r): r for r in read_rows(out)}
    worlds = {}
    rows = []
    missing = 0
    for spec in plan:
        preset = spec[0]
        if preset not in worlds:
            worlds[preset] = World(preset_config(preset), cache_dir=args.cache_dir)
        row_key = tuple(str(x) for x in (kind, preset, worlds[preset].cfg.key(target_type=spec[4])) + spec[1:])
        if row_key in done:
            rows.append(done[row_key])
            continue
        if args.report_only:
            missing += 1
            continue
        row = run_episode(kind, worlds[preset], *spec[1:])
        append_rows(out, FIELDS, [row])
        print("  " + ", ".join(f"{k}={row[k]}" for k in ("preset", "n_targets", "n_grains", "grain_type", "pile_seed",
                                                          "pick_seed", "n_picked", "episode_wall_s", "healthy")),
              file=sys.stderr, flush=True)
        rows.append({k: str(v) for k, v in row.items()})
    if args.report_only:
        print(f"report only: {len(rows)} of {len(plan)} planned episodes found in {out} ({missing} not run)")
        if not rows:
            raise SystemExit("nothing to report: no planned episode of this physics has been run")
    return rows


def sized(preset: str, size: str, constant_density: bool) -> str:
    """The preset a size runs with: itself, or with the container widened to the 50/50 density."""
    if not constant_density:
        return preset
    nt, ng = (int(x) for x in size.split(","))
    d = round(default_config(preset.partition(":")[0]).container.diameter * np.sqrt((nt + ng) / 100), 4)
    return f"{preset}{',' if ':' in preset else ':'}container.diameter={d}"


def speed(args):
    # the preset each (preset, size) runs with, once: rows are matched to it below
    name = {(p, size): sized(p, size, args.constant_density) for p in args.presets for size in args.sizes}
    plan = []
    for size in args.sizes:
        nt, ng = (int(x) for x in size.split(","))
        for preset in args.presets:
            for nc in args.types:
                for s in range(args.seeds):
                    plan.append((name[preset, size], nt, ng, nc, args.target_type, s, s))
    rows = _episodes(args, "speed", plan)
    print(f"\ncommand: python benchmarks/bench_world.py {' '.join(sys.argv[1:])}")
    print(f"{'N_t,N_g':>8} {'preset':>9} {'type':>4} {'pile s':>7} {'episode s':>9} {'wall/sim':>8} "
          f"{'ratio':>6} {'x naive':>8} {'x ref':>7} {'healthy':>7}")
    for size in args.sizes:
        nt, ng = size.split(",")
        for nc in args.types:
            sel = [r for r in rows if r["n_targets"] == nt and r["n_grains"] == ng and r["grain_type"] == str(nc)]
            med = {p: statistics.median(float(r["episode_wall_s"]) for r in sel if r["preset"] == name[p, size])
                   for p in args.presets if any(r["preset"] == name[p, size] for r in sel)}
            for p in args.presets:
                rs = [r for r in sel if r["preset"] == name[p, size]]
                if not rs:
                    continue
                ep = med[p]
                per_sim = statistics.median(float(r["pick_wall_s"]) / float(r["sim_s"]) for r in rs)
                pile = statistics.median(float(r["pile_wall_s"]) for r in rs)
                ratio = statistics.mean(float(r["picking_ratio"]) for r in rs)
                xn = f"{med['naive'] / ep:.1f}" if "naive" in med else "n/a"
                xr = f"{med['reference'] / ep:.1f}" if "reference" in med else "n/a"
                ok = sum(int(r["healthy"]) for r in rs)
                print(f"{nt:>4},{ng:<3} {p:>9} {nc:>4} {pile:>7.1f} {ep:>9.2f} {per_sim:>8.1f} {ratio:>6.3f} "
                      f"{xn:>8} {xr:>7} {ok:>4}/{len(rs)}")
    print("episode s: naive = pile + pick (no pile cache); others = pick on a cached pile (pile s, once per pile).")
    if args.constant_density:
        print("container diameter per size (constant density): "
              + ", ".join(f"{size}: {name[args.presets[0], size].rpartition('=')[2]} m" for size in args.sizes))
    if len(args.sizes) >= 2:
        print("\ncost growth: episode wall time ~ (N_t + N_g)^k, least squares in log-log over the sizes")
        for p in args.presets:
            for nc in args.types:
                pts = []
                for size in args.sizes:
                    nt, ng = size.split(",")
                    w = [float(r["episode_wall_s"]) for r in rows if r["preset"] == name[p, size]
                         and r["grain_type"] == str(nc) and r["n_targets"] == nt and r["n_grains"] == ng]
                    if w:
                        pts.append((int(nt) + int(ng), statistics.median(w)))
                if len(pts) >= 2:
                    x, y = np.log([q[0] for q in pts]), np.log([q[1] for q in pts])
                    k = np.polyfit(x, y, 1)[0]
                    print(f"  {p:>9} type {nc}: k = {k:.2f} over N_t + N_g = {[q[0] for q in pts]}")


def accuracy(args):
    plan = [(p, args.nt, args.ng, args.grain_type, args.target_type, e % args.piles, e)
            for p in args.presets for e in range(args.episodes)]
    rows = _episodes(args, "accuracy", plan)
    print(f"\ncommand: python benchmarks/bench_world.py {' '.join(sys.argv[1:])}")
    print(f"N_t={args.nt}, N_g={args.ng}, grain type {args.grain_type}, {args.target_type}; episode e: pile seed "
          f"e % {args.piles}, pick seed e")
    _accuracy_table(rows, args.presets)
    # A row's ``healthy`` is its pile's and pick's health when it was written; a pile written
    # before a check existed (strands through the wall: session 14) is judged again on load.
    # Piles held by the cache are judged now; rows on a pile flagged now are left out below.
    piles = [(args.target_type, args.nt, seed) for seed in range(args.piles)]
    judged = {p: World(preset_config(p), cache_dir=args.cache_dir).judge_cached(piles) for p in args.presets}
    if judged[args.presets[0]] is None:  # neither --cache-dir nor $TANGLE_GYM_CACHE
        return
    flagged = {(p, str(s)) for p, (bad, _) in judged.items() for _, _, s in bad}
    unknown = {(p, str(s)) for p, (_, missing) in judged.items() for _, _, s in missing}
    print(f"\npiles judged now from --cache-dir: flagged: {', '.join(sorted(' '.join(x) for x in flagged)) or 'none'}; "
          f"not in the cache (not judged): {', '.join(sorted(' '.join(x) for x in unknown)) or 'none'}")
    kept = [r for r in rows if int(r["healthy"]) and (r["preset"], r["pile_seed"]) not in flagged]
    if len(kept) < len(rows):
        print(f"healthy picks on piles healthy now ({len(kept)} of {len(rows)} rows):")
        _accuracy_table(kept, args.presets)


def _accuracy_table(rows, presets):
    mine = {p: [r for r in rows if r["preset"] == p] for p in presets}
    mine = {p: m for p, m in mine.items() if m}
    by = {p: np.array([float(r["picking_ratio"]) for r in m]) for p, m in mine.items()}
    wall = {p: statistics.median(float(r["pick_wall_s"]) for r in m) for p, m in mine.items()}
    print(f"{'preset':>9} {'n':>3} {'mean ratio':>10} {'95% CI':>8} {'diff to ref':>11} {'95% CI':>8} "
          f"{'pick s (med)':>12} {'healthy':>8} {'left on pile':>12}")
    ref = by.get("reference")
    for p, x in by.items():
        ok = sum(int(r["healthy"]) for r in mine[p])
        if ref is not None and p != "reference" and len(ref) > 1 and len(x) > 1:
            d, half = welch_diff(x, ref)
            dd = f"{d:+.3f} {half:>8.3f}"
        else:
            dd = f"{'':>11} {'':>8}"
        print(f"{p:>9} {len(x):>3} {x.mean():>10.3f} {mean_ci(x):>8.3f} {dd} {wall[p]:>12.2f} {ok:>5}/{len(x)} "
              f"{left_on_pile(mine[p]):>12}")


def left_on_pile(rows) -> str:
    """"K/R": of the R strands the rim rule counts (every link 5 mm above the rim: picked plus
    ``n_on_pile``), the K that the clear count leaves out because they still touch the pile.
    "n/a" where a row was written before the column (session 35)."""
    if any(str(r.get("n_on_pile", "")).strip() == "" for r in rows):
        return "n/a"
    on = sum(int(r["n_on_pile"]) for r in rows)
    return f"{on}/{on + sum(int(r['n_picked']) for r in rows)}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--sizes", nargs="+", default=["50,50"])
    sp.add_argument("--presets", nargs="+", default=["naive", "fast", "default", "reference"])
    sp.add_argument("--types", nargs="+", type=int, default=[0, 4])
    sp.add_argument("--seeds", type=int, default=3)
    sp.add_argument("--target-type", default="non-spiky")
    sp.add_argument("--out", default="benchmarks/results/speed.csv")
    sp.add_argument("--constant-density", action="store_true",
                    help="widen the container with the counts (diameter ~ sqrt(N_t + N_g)): the 50/50 pile density")
    ac = sub.add_parser("accuracy")
    ac.add_argument("--presets", nargs="+", default=["fast", "default", "reference"])
    ac.add_argument("--episodes", type=int, default=20)
    ac.add_argument("--piles", type=int, default=4)
    ac.add_argument("--nt", type=int, default=50)
    ac.add_argument("--ng", type=int, default=50)
    ac.add_argument("--grain-type", type=int, default=4)
    ac.add_argument("--target-type", default="non-spiky")
    ac.add_argument("--out", default="benchmarks/results/accuracy.csv")
    for p in (sp, ac):
        p.add_argument("--cache-dir", default=None, help="on-disk pile cache (default: $TANGLE_GYM_CACHE or memory); "
                       "accuracy also judges the cached piles now and reports the rows on healthy piles apart")
        p.add_argument("--report-only", action="store_true",
                       help="run nothing: report the planned episodes already in --out")
    args = ap.parse_args(argv)
    {"speed": speed, "accuracy": accuracy}[args.cmd](args)


if __name__ == "__main__":
    main()

"""Pick-only variants of a preset, timed and counted on the very same settled piles.

Run: python benchmarks/pick_variants.py --variants V [V ...] [--preset default] [--target-type spiky]
                                        [--nt 50] [--ng 50] [--grain-type 4] [--episodes 0:0 1:1]
                                        [--cache-dir DIR] [--out CSV]

Each episode ``P:S`` takes the preset's settled pile of seed ``P`` (from ``--cache-dir`` when it
holds it, else poured by the preset) and picks on it with pick seed ``S``, first with the preset
itself and then with each variant, one after the other in this process, so the timings are of one
run.  A variant is the preset with ``bench_world.py``'s changes
(``default:solver.solver=CG,solver.iterations=50``) and acts in the pick only: it must keep the
preset's targets and container (the pile's bodies), and its pile, poured by the variant itself,
would differ (the solver, for one, settles the pile), which is what ``bench_world.py accuracy``
measures.  Here both picks start from the same state, so their outcomes pair episode by episode.

Prints one line per pick (picked, the strands above the rim left out as on the pile, wall s,
healthy, problems; the CSV adds the grains lifted, the simulated time of full contact and the
simulated seconds) and, per variant, the median wall time and its ratio to the preset's in the
same run.  The wall time is the pick's alone: every config's scene is built before its timer
starts.  ``--out`` appends the picks to a CSV.
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.experiments.runner import append_rows  # noqa: E402
from tangle_gym.geometry import GrainSpec  # noqa: E402
from tangle_gym.world import PickParams, World  # noqa: E402
from tangle_gym.world.protocol import pick, pick_scene  # noqa: E402

FIELDS = ["preset", "variant", "n_targets", "n_grains", "grain_type", "target_type", "pile_seed", "pick_seed",
          "n_picked", "grains_lifted", "contact_time", "sim_s", "pick_wall_s", "healthy", "problems", "n_on_pile"]


def _episode(text: str) -> tuple[int, int]:
    try:
        pile_seed, pick_seed = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"an episode is PILE_SEED:PICK_SEED, e.g. 0:0, got {text!r}") from None
    return pile_seed, pick_seed


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", nargs="+", required=True)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--target-type", default="spiky")
    ap.add_argument("--nt", type=int, default=50)
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--grain-type", type=int, default=4)
    ap.add_argument("--episodes", nargs="+", type=_episode, default=[(0, 0), (1, 1)])
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    base = preset_config(args.preset)
    variants = {}
    for name in args.variants:
        cfg = preset_config(name)
        if (cfg.targets, cfg.container) != (base.targets, base.container):
            raise SystemExit(f"variant {name!r} changes the targets or the container: its picks cannot start "
                             f"from {args.preset!r}'s piles (compare its own piles with bench_world.py accuracy)")
        variants[name] = cfg
    world = World(base, cache_dir=args.cache_dir)
    params = PickParams(GrainSpec(args.grain_type), grain_count=args.ng)
    print(f"{args.preset}: {args.nt} {args.target_type} targets, {args.ng} type-{args.grain_type} grains; "
          f"every pick of an episode starts from the same settled pile")
    rows = []
    for pile_seed, pick_seed in args.episodes:
        pile = world.pile(pile_seed, args.target_type, args.nt)
        # the pile is the preset's; pick() checks a pile's key against its config's, and a
        # variant's pile key differs (its solver would have settled the pile), so the variant
        # gets the same state without the key
        bare = dataclasses.replace(pile, key="")
        for name, cfg in [(args.preset, base), *variants.items()]:
            scene = pick_scene(cfg, pile, params)  # built outside the timer, for every config alike
            t = time.perf_counter()
            res = pick(cfg, pile if cfg is base else bare, params, seed=pick_seed, scene=scene)
            row = dict(preset=args.preset, variant=name, n_targets=args.nt, n_grains=args.ng,
                       grain_type=args.grain_type, target_type=args.target_type, pile_seed=pile_seed,
                       pick_seed=pick_seed, n_picked=res.n_picked, grains_lifted=res.grains_lifted,
                       contact_time=round(res.contact_time, 6), sim_s=round(res.sim_time, 6), pick_wall_s=round(time.perf_counter() - t, 3),
                       healthy=int(res.health.ok), problems="; ".join(res.health.problems), n_on_pile=res.n_on_pile)
            rows.append(row)
            print(f"  pile {pile_seed} pick {pick_seed}  {name}: picked {row['n_picked']} "
                  f"(on the pile {row['n_on_pile']}), {row['pick_wall_s']} s, "
                  f"healthy {row['healthy']}" + (f" ({row['problems'][:160]})" if row["problems"] else ""), flush=True)
    base_s = statistics.median(r["pick_wall_s"] for r in rows if r["variant"] == args.preset)
    print("median pick wall s (x the preset's, same run):")
    for name in [args.preset, *variants]:
        mine = [r for r in rows if r["variant"] == name]
        s = statistics.median(r["pick_wall_s"] for r in mine)
        healthy = sum(r["healthy"] for r in mine)
        print(f"  {name}: {s:.2f} ({s / base_s:.2f}x), {healthy}/{len(mine)} healthy, "
              f"picked {', '.join(str(r['n_picked']) for r in mine)}")
    if args.out:
        append_rows(args.out, FIELDS, rows)
    return rows


if __name__ == "__main__":
    main()

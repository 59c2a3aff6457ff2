"""Could a part of the pile be frozen during a pick?  Contacts between strands far from every grain.

Run: python benchmarks/pile_reach.py [--preset default] [--target-type non-spiky spiky] [--nt 50]
                                     [--ng 50] [--grain-type 4] [--seeds 2] [--cache-dir DIR]

A hand-made freeze (held poses, no contacts among the frozen strands) can only save the
target-target contacts of strands that no grain can reach in the phase: those are the candidates.
Every 10 steps of a pick (the world's observer) it counts, per phase, all contacts, the
target-target ones, and those between two strands each of whose link centres is more than
``r`` from every grain centre (r = 10, 20, 30 mm), and prints the means over the samples and the
candidates' share of all contacts.  Pick seed = pile seed = s.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from tangle_gym.geometry import GrainSpec
from tangle_gym.world import PickParams, World

PHASES = ("drop", "approach", "lift", "hold")
RADII = (0.01, 0.02, 0.03)


def contact_sampler(stats: dict):
    """An observer adding (contacts, target-target, far pairs per radius) to ``stats[phase]``."""
    fixed = {}  # per scene, once: which bodies are target links, and the links

    def observe(phase, scene, d):
        m, n = scene.model, d.ncon
        if fixed.get("scene") is not scene:
            links = scene.target_bodies.ravel()
            is_target = np.zeros(m.nbody, bool)
            is_target[links] = True
            fixed.update(scene=scene, links=links, is_target=is_target)
        links, is_target, tree = fixed["links"], fixed["is_target"], m.body_treeid
        b1 = m.geom_bodyid[d.contact.geom1[:n]]
        b2 = m.geom_bodyid[d.contact.geom2[:n]]
        gap = np.linalg.norm(d.xipos[links][:, None, :] - d.xipos[scene.grain_body][None], axis=2).min(axis=1)
        tree_gap = np.full(m.ntree, np.inf)
        np.minimum.at(tree_gap, tree[links], gap)
        tt = is_target[b1] & is_target[b2]
        far = [int((tt & (tree_gap[tree[b1]] > r) & (tree_gap[tree[b2]] > r)).sum()) for r in RADII]
        stats.setdefault(phase, []).append([n, int(tt.sum())] + far)
    return observe


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--target-type", nargs="+", default=["non-spiky", "spiky"])
    ap.add_argument("--nt", type=int, default=50)
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--grain-type", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    world = World(a.preset, cache_dir=a.cache_dir)
    print(f"command: python benchmarks/pile_reach.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"{'targets':>9} {'seed':>4} {'phase':>8} {'samples':>7} {'contacts':>8} {'tgt-tgt':>7} "
          + " ".join(f"{'far>' + str(round(r * 1000)) + 'mm':>9}" for r in RADII) + "  (share of all contacts)")
    for tt in a.target_type:
        for s in range(a.seeds):
            pile = world.pile(s, tt, a.nt)
            stats: dict = {}
            res = world.pick(pile, PickParams(GrainSpec(a.grain_type), grain_count=a.ng), seed=s,
                             observer=contact_sampler(stats))
            for ph in PHASES:
                if ph not in stats:
                    continue
                x = np.array(stats[ph], float)
                tot = max(x[:, 0].sum(), 1.0)
                far = " ".join(f"{x[:, 2 + i].mean():>4.0f} {x[:, 2 + i].sum() / tot:.2f}" for i in range(len(RADII)))
                print(f"{tt:>9} {s:>4} {ph:>8} {len(x):>7} {x[:, 0].mean():>8.0f} {x[:, 1].mean():>7.0f} {far}")
            print(f"{tt:>9} {s:>4} picked {res.n_picked} of {a.nt}, healthy {res.health.ok}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

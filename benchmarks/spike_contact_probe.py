"""Which geoms a spiky pile's contacts join, and what leaving out the spike-spike ones would buy.

Run: python benchmarks/spike_contact_probe.py [--preset default] [--piles 0 1 2] [--nt 50] [--cache-dir D]

A probe, not a preset choice (session 31).  For each pile it first counts the contacts in the middle
of the drop, the approach and the lift of one pick by the classes of their two geoms: ``link`` (a
stem's capsule), ``spike`` (a spike's capsule) and ``other`` (grains, container, floor, magnet).
Then it picks the same pile twice with the same seed, with the scene as built and with the
spike-spike pairs filtered out (each spike geom gets a contype bit of its own that no spike's
conaffinity holds, so a spike still touches stems, grains and walls), and prints both picks' wall
time and picked count.  The settled pile is the same in both (it was poured with every contact);
only the pick leaves the spike-spike contacts out.  The scene is restored afterwards.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.geometry import GrainSpec  # noqa: E402
from tangle_gym.world import PickParams, World  # noqa: E402
from tangle_gym.world.scene import GRAIN, MAGNET, STATIC, TARGET  # noqa: E402

#: a contype bit above every contact group of tangle_gym.world.scene (16 with its 1, 2, 4, 8)
SPIKE_BIT = 1 << (STATIC | GRAIN | TARGET | MAGNET).bit_length()


def classes(scene):
    """(link geom ids, spike geom ids) of the scene's strands: a link body's first geom is its capsule."""
    spikes = scene.spike_geoms
    return set(np.setdiff1d(scene.target_geoms, spikes).tolist()), spikes.tolist()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--piles", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--nt", type=int, default=50, help="targets and type-4 grains")
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    w = World(preset_config(a.preset), cache_dir=a.cache_dir)
    print(f"command: python benchmarks/spike_contact_probe.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"MuJoCo {mujoco.__version__}, {a.preset}, {a.nt} spiky targets, {a.nt} type-4 grains")
    for p in a.piles:
        pile = w.pile(p, "spiky", a.nt)
        params = PickParams(GrainSpec(4), grain_count=a.nt)
        scene = w.scene(pile, params)
        m = scene.model
        links, spikes = classes(scene)
        frames = {}

        def obs(phase, _scene, data):
            frames.setdefault(phase, []).append((data.qpos.copy(), data.mocap_pos.copy()))

        contype = m.geom_contype[spikes].copy()  # the probe changes only the spikes' contype
        runs = {}
        try:
            for label in ("all contacts", "no spike-spike"):
                if label == "no spike-spike":
                    # a pair collides when (type1 & aff2) or (type2 & aff1): SPIKE_BIT is in no spike's
                    # conaffinity, and a spike's conaffinity still holds the stems', grains' and walls' bits
                    m.geom_contype[spikes] = SPIKE_BIT
                t0 = time.perf_counter()
                r = w.pick(pile, params, seed=p, observer=obs if label == "all contacts" else None)
                runs[label] = (time.perf_counter() - t0, r.n_picked, r.health.ok)
            filtered = counts(m, frames["approach"][len(frames["approach"]) // 2], links, spikes)
        finally:
            m.geom_contype[spikes] = contype
        print(f"pile {p}: {len(links)} stem links, {len(spikes)} spikes")
        for phase in ("drop", "approach", "lift"):
            c = counts(m, frames[phase][len(frames[phase]) // 2], links, spikes)
            print(f"  {phase:>8}: {sum(c.values())} contacts; " + ", ".join(f"{k} {n}" for k, n in c.most_common()))
        print(f"  with the filter, the same approach state: {sum(filtered.values())} contacts, "
              f"spike-spike {filtered.get('spike-spike', 0)}")
        for label, (s, n, ok) in runs.items():
            print(f"  pick, {label:>14}: {s:6.2f} s, picked {n} of {a.nt}, healthy {ok}")


def counts(m, state, links, spikes) -> Counter:
    """Contacts at ``state`` (qpos, mocap_pos) by the classes of their two geoms (link, spike, other)."""
    spike_set = set(spikes)

    def kind(g):
        return "link" if g in links else "spike" if g in spike_set else "other"

    d = mujoco.MjData(m)
    d.qpos[:], d.mocap_pos[:] = state
    mujoco.mj_forward(m, d)
    return Counter("-".join(sorted((kind(d.contact.geom1[i]), kind(d.contact.geom2[i])))) for i in range(d.ncon))


if __name__ == "__main__":
    main()

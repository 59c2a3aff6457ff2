"""How many strands do the grains touch, against the number of targets?  A probe of the grid's picks.

Run: python benchmarks/grain_reach.py [--target-type spiky non-spiky] [--nt 50 200] [--ng 50]
                                      [--grain-type 4] [--seeds 3] [--first-seed 0] [--preset default]
                                      [--cache-dir DIR]

It runs the picking grid's own episode (``picking_grid.grid_pick_params``, pile seed = pick seed
= replica), so on the machine that ran the grid it repeats the grid's rows, and samples the
contacts every few steps (the world's observer).  Per pick it prints: the strands that a grain
touches at the end of the approach (when the magnet is on the cluster), the most strands touched
at once in the lift, both also as a share of N_t, the strands picked, the pile's top (95th
percentile of the link centres' heights at the drop's first sample, m) and how deep below it the
grains' median centre sits at the end of the approach (m).  It tells whether a picking ratio that
does not fall with N_t comes from the grains' reach (the share of the strands they touch) or
from what becomes of a touched strand (picked / touched; docs/reproduction.md, section 4).

Since session 29 it also prints, per pick, the picked strands that a grain touched when the
magnet was on (``held``) and those that no grain touched at any sample of the pick, from the
drop to the hold (``carried``: lifted by other strands), and, per target type and N_t, the picked
share of the touched strands by how far each one's highest link centre is below the pile top
when the magnet is on (``--depth-bins``, m), and by whether the strand reaches the container's
wall then (a link centre within ``WALL_REACH`` of it) and by the height of its lowest link
centre above the container's floor (``LOW_BINS``; a strand resting on the floor is anchored
below the grains).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from bench_world import preset_config

from tangle_gym.experiments.picking_grid import grid_pick_params
from tangle_gym.world import World


#: m, a strand "reaches the wall" when one of its link centres is this close to the container's inner wall
WALL_REACH = 0.003
#: m, edges of the bins of a touched strand's lowest link centre above the container's floor
LOW_BINS = (0.005, 0.02, 0.04)


def touch_sampler(stats: dict):
    """An observer adding, per phase, samples of (strands touched by a grain, median grain centre
    height in m); at its first sample it also sets ``stats["pile top"]``, the 95th percentile of
    the link centres' heights (m), before a grain has landed.  It also keeps, in ``stats``,
    ``"touched ids"`` (the strands a grain touches at the latest sample of the approach),
    ``"touched tops"`` (their highest link centres then, m), ``"touched bottoms"`` (their
    lowest link centres then, m above the container's floor), ``"touched radii"`` (their link
    centres' largest distance from the container's axis then, m) and ``"ever"`` (every strand a
    grain touched at any sample, a set)."""
    fixed = {}

    def observe(phase, scene, d):
        m, n = scene.model, d.ncon
        if fixed.get("scene") is not scene:
            strand = np.full(m.nbody, -1)
            for i, row in enumerate(scene.target_bodies):
                strand[row] = i
            grain = np.zeros(m.nbody, bool)
            grain[scene.grain_body] = True
            fixed.update(scene=scene, strand=strand, grain=grain)
            stats.setdefault("pile top", float(np.percentile(d.xipos[scene.target_bodies.ravel(), 2], 95)))
        strand, grain = fixed["strand"], fixed["grain"]
        b1, b2 = m.geom_bodyid[d.contact.geom1[:n]], m.geom_bodyid[d.contact.geom2[:n]]
        hit = np.concatenate([strand[b2][grain[b1]], strand[b1][grain[b2]]])
        ids = np.unique(hit[hit >= 0])
        stats.setdefault(phase, []).append((len(ids), float(np.median(d.xipos[scene.grain_body, 2]))))
        stats.setdefault("ever", set()).update(ids.tolist())
        if phase == "approach":
            stats["touched ids"] = ids
            links = d.xipos[scene.target_bodies[ids]]
            stats["touched tops"] = links[..., 2].max(axis=1)
            # the container's floor's top face is its carrier's z (scene._add_container)
            stats["touched bottoms"] = links[..., 2].min(axis=1) - d.mocap_pos[scene.container_mocap, 2]
            axis = d.mocap_pos[scene.container_mocap, :2]
            stats["touched radii"] = np.linalg.norm(links[..., :2] - axis, axis=-1).max(axis=1)
    return observe


def _share_table(title, records, column, bins) -> list[str]:
    """Lines of picked / touched per (target type, N_t) and bin of ``records``' ``column``:
    ``bins`` are {label: (low, high)} (a value in [low, high); clipped at 0 from below)."""
    out = [title, f"{'targets':>9} {'N_t':>4} " + " ".join(f"{b:>14}" for b in bins)]
    for tt, nt in dict.fromkeys((r[0], r[1]) for r in records):
        v = np.array([max(float(r[column]), 0.0) for r in records if r[:2] == (tt, nt)])
        pk = np.array([r[3] for r in records if r[:2] == (tt, nt)], bool)
        cells = []
        for lo, hi in bins.values():
            sel = (v >= lo) & (v < hi)
            cells.append(f"{f'{pk[sel].sum()}/{sel.sum()} ({pk[sel].mean():.2f})' if sel.any() else '-':>14}")
        out.append(f"{tt:>9} {nt:>4} {' '.join(cells)}")
    return out


def _mm_bins(edges) -> dict:
    """{"0-5 mm": (0, 0.005), ..., ">40 mm": (0.04, inf)} of bin edges in m."""
    e = [0.0] + list(edges) + [np.inf]
    return {(f"{lo * 1e3:.0f}-{hi * 1e3:.0f} mm" if np.isfinite(hi) else f">{lo * 1e3:.0f} mm"): (lo, hi)
            for lo, hi in zip(e[:-1], e[1:])}


def share_tables(records, depth_bins) -> list[str]:
    """Lines of the picked share of touched strands by depth below the pile top, per (target
    type, N_t), by whether the strand reaches the wall and by the height of its lowest link
    centre: ``records`` are (target type, N_t, depth in m, picked, at the wall, lowest link
    centre's height in m) of every touched strand; ``depth_bins`` are the depth bins' edges (m)."""
    return (_share_table("picked / touched by the touched strand's depth below the pile top (its highest link "
                         "centre, magnet on; above the top counts as 0):", records, 2, _mm_bins(depth_bins))
            + _share_table(f"picked / touched by whether the touched strand reaches the wall (a link centre "
                           f"within {WALL_REACH * 1e3:.0f} mm of it, magnet on):", records, 4,
                           {"at the wall": (1, 2), "clear of it": (0, 1)})
            + _share_table("picked / touched by the height of the touched strand's lowest link centre above "
                           "the container's floor (magnet on):", records, 5, _mm_bins(LOW_BINS)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="default",
                    help='a preset or a variant of one, e.g. "default:container.height=0.1" (bench_world.py)')
    ap.add_argument("--target-type", nargs="+", default=["spiky", "non-spiky"])
    ap.add_argument("--nt", type=int, nargs="+", default=[50, 200])
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--grain-type", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--depth-bins", type=float, nargs="+", default=[0.005, 0.01, 0.02],
                    help="edges (m) of the depth bins of the picked / touched table")
    a = ap.parse_args(argv)
    world = World(preset_config(a.preset), cache_dir=a.cache_dir)
    print(f"command: python benchmarks/grain_reach.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"{'targets':>9} {'N_t':>4} {'seed':>4} {'touched':>7} {'share':>6} {'lift max':>8} {'share':>6} "
          f"{'picked':>6} {'pile top':>8} {'depth':>6} {'held':>4} {'carried':>7} {'healthy':>7} {'wall s':>6}")
    records = []
    wall_r = world.cfg.container.diameter / 2 - WALL_REACH  # m from the axis: a strand at the wall
    for tt in a.target_type:
        for nt in a.nt:
            for s in range(a.first_seed, a.first_seed + a.seeds):
                pile = world.pile(s, tt, nt)
                stats: dict = {}
                res = world.pick(pile, grid_pick_params(a.grain_type, a.ng), seed=s, observer=touch_sampler(stats))
                top = stats.get("pile top", np.nan)
                touched, z_grain = stats["approach"][-1] if "approach" in stats else (0, np.nan)
                lift = max((x[0] for x in stats.get("lift", [])), default=0)
                ids = stats.get("touched ids", np.zeros(0, int))
                held = int(res.picked[ids].sum())
                carried = int(sum(1 for i in np.flatnonzero(res.picked) if i not in stats.get("ever", ())))
                records += [(tt, nt, top - z, bool(res.picked[i]), bool(rad >= wall_r), low)
                            for i, z, rad, low in zip(ids, stats["touched tops"], stats["touched radii"],
                                                      stats["touched bottoms"])] if len(ids) else []
                print(f"{tt:>9} {nt:>4} {s:>4} {touched:>7} {touched / nt:>6.3f} {lift:>8} {lift / nt:>6.3f} "
                      f"{res.n_picked:>6} {top:>8.3f} {top - z_grain:>6.3f} {held:>4} {carried:>7} "
                      f"{str(res.health.ok):>7} {res.wall_time:>6.0f}")
    print("\n".join(share_tables(records, sorted(a.depth_bins))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The health of settled piles, one row a pile: what the report flags, strands threaded through
the container wall (per phase), and each phase's deepest contact with the two geoms that
reached it (the report's ``PhaseHealth.deepest_pair``), by MuJoCo's contact depths and by the
geometric reading (``PhaseHealth.geometric_penetration_ratio``: capsule-box depths from the poses).

``--audit DIR`` judges every pile file cached in DIR by one of ``--presets`` in its final state:
the strands with a capsule (stem or spike) whose centre line reaches a wall stave's mid-plane
(geometric reading >= 0.99), i.e. embedded in the wall; MuJoCo 4.0.1's contact depth misses them.

``--placed`` prints, instead, how far the pour's placed strands (before any step) reach past the
container's inner radius and how many contacts they make with the wall staves, for each preset
and target type: the "tangent" placement of the piles before session 17 started the outer ring
inside the wall (``TargetConfig.arc_start``).

Usage::

    python benchmarks/pile_health.py --presets fast default --targets 30 50 --seeds 6 --target-types spiky
    python benchmarks/pile_health.py --presets fast:container.strand_wall_thickness=0.004 --targets 30 --seeds 6
    python benchmarks/pile_health.py --presets default reference --audit /tmp/tgcache_acc4
    python benchmarks/pile_health.py --presets fast fast:targets.arc_start=tangent --targets 50 --seeds 6 --placed

``--presets`` takes ``bench_world.py``'s variants (``preset:section.field=value``).  With
``--cache-dir`` piles are read from (and written to) that cache; a pile file written before
the strands' wall check is judged on load (:meth:`tangle_gym.world.World.pile`); one written
before the report named the deepest pair (session 15) shows ``-`` for it.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.world import HealthMonitor, World, build_scene  # noqa: E402


def pile_table(presets, targets, seeds: int, target_types, cache_dir=None) -> list:
    """Print one markdown row a pile and return the rows as dicts."""
    rows = []
    print(f"MuJoCo {mujoco.__version__}")
    print("| preset | targets | seed | healthy | problems | threaded strands (per phase) | settle s | deepest ratio per phase (pair) "
          "| geometric reading per phase (pair) |")
    print("| --- | --- | ---: | --- | --- | --- | ---: | --- | --- |")
    for label in presets:
        world = World(preset_config(label), cache_dir=cache_dir)
        for nt in targets:
            for tt in target_types:
                for seed in range(seeds):
                    t = time.perf_counter()
                    pile = world.pile(seed, tt, nt)
                    wall_s = time.perf_counter() - t
                    ph = pile.health.phases
                    # the report names each phase's deepest pair (PhaseHealth.deepest_pair); a pile
                    # file written before it did has none
                    deep = ", ".join(f"{p.phase} {p.max_penetration_ratio:.2f} ({p.deepest_pair})"
                                     for p in ph if p.deepest_pair) or "-"
                    geo = ", ".join(f"{p.phase} {p.geometric_penetration_ratio:.2f} ({p.geometric_deepest_pair})"
                                    for p in ph if p.geometric_deepest_pair) or "-"
                    threaded = " / ".join(str(p.targets_in_wall) for p in ph)
                    print(f"| {label} | {nt} {tt} | {seed} | {pile.health.ok} | {'; '.join(pile.health.problems) or '-'} "
                          f"| {threaded} | {wall_s:.1f} | {deep} | {geo} |", flush=True)
                    rows.append(dict(preset=label, n_targets=nt, target_type=tt, seed=seed, ok=pile.health.ok,
                                     threaded=[p.targets_in_wall for p in ph],
                                     worst={p.phase: (p.max_penetration_ratio, p.deepest_pair) for p in ph},
                                     geometric={p.phase: (p.geometric_penetration_ratio, p.geometric_deepest_pair)
                                                for p in ph}))
    return rows


def embedded_strands(cfg, pile) -> tuple:
    """(strands, deepest): the strands of ``pile`` (indices) with a capsule-box contact whose
    geometric reading is at least 0.99 (a centre line at a wall stave's mid-plane) in its final
    state, and the deepest geometric reading of any contact there."""
    sc = build_scene(cfg, (), pile.n_targets, pile.target_type)
    data = mujoco.MjData(sc.model)
    data.qpos[: pile.qpos.size] = pile.qpos
    mujoco.mj_forward(sc.model, data)
    if not data.ncon:
        return np.zeros(0, int), 0.0
    g1, g2, _, geo, capsule_box = HealthMonitor(sc).contact_ratios(data)
    strand_of = np.full(sc.model.nbody, -1)
    strand_of[sc.target_bodies] = np.arange(pile.n_targets)[:, None]
    deep = (geo >= 0.99) & capsule_box
    owners = np.concatenate([strand_of[sc.model.geom_bodyid[g1[deep]]], strand_of[sc.model.geom_bodyid[g2[deep]]]])
    return np.unique(owners[owners >= 0]), float(geo.max())


def placed(presets, targets, seeds: int, target_types) -> list:
    """Print one row per (preset, N_t, target type): over ``seeds`` placements, the furthest reach
    past the container's inner radius (mm; negative: clear of it) of any stem and of any geom
    (spikes included), the deepest geometric reading and the mean number of wall contacts."""
    from tangle_gym.world.protocol import place_targets

    rows = []
    print("| preset | targets | stems past the inner radius, max (mm) | any geom, max (mm) | deepest geometric reading "
          "| wall contacts (mean) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for label in presets:
        cfg = preset_config(label)
        r_in = cfg.container.diameter / 2
        for nt in targets:
            for tt in target_types:
                sc = build_scene(cfg, (), nt, tt)
                m, d = sc.model, mujoco.MjData(sc.model)
                mon = HealthMonitor(sc)
                geoms = np.flatnonzero(np.isin(m.geom_bodyid, sc.target_bodies.ravel()))
                stem = np.isin(geoms, m.body_geomadr[sc.target_bodies.ravel()])
                out = []
                for seed in range(seeds):
                    d.qpos[: sc.n_target_qpos] = place_targets(sc, np.random.default_rng(seed))
                    mujoco.mj_forward(m, d)
                    mon.begin(d, "placed")
                    h = mon.end(d)
                    p = d.geom_xpos[geoms]
                    ax = d.geom_xmat[geoms].reshape(-1, 3, 3)[:, :, 2] * m.geom_size[geoms, 1:2]
                    ends = np.stack([p - ax, p + ax], 1)
                    reach = np.hypot(ends[..., 0], ends[..., 1]).max(axis=1) + m.geom_size[geoms, 0] - r_in
                    wall = sum(any(mon.geom_label(g).startswith("stave") for g in (d.contact.geom1[k], d.contact.geom2[k]))
                               for k in range(d.ncon))
                    out.append((reach[stem].max(), reach.max(), h.geometric_penetration_ratio, wall))
                o = np.array(out)
                rows.append(dict(preset=label, n_targets=nt, target_type=tt, stem_reach=o[:, 0].max(),
                                 reach=o[:, 1].max(), geometric=o[:, 2].max(), wall_contacts=o[:, 3].mean()))
                print(f"| {label} | {nt} {tt} | {1e3 * o[:, 0].max():+.2f} | {1e3 * o[:, 1].max():+.2f} | "
                      f"{o[:, 2].max():.2f} | {o[:, 3].mean():.0f} |", flush=True)
    return rows


def audit(presets, cache_dir) -> list:
    """Judge every pile cached in ``cache_dir`` by one of ``presets`` (matched by key; a preset's
    piles of the old placement too, labelled "(tangent)") in its final state; print one summary
    row per (preset, target count, type) and return one dict a pile."""
    rows = []
    files = {f.name[len("pile-"):-len(".npz")]: f for f in Path(cache_dir).glob("pile-*.npz")}
    configs = {}
    for label in presets:
        cfg = preset_config(label)
        configs[label] = cfg
        if cfg.targets.arc_start != "tangent":  # the same preset's piles poured before session 17
            configs[f"{label} (tangent)"] = cfg.replace(targets=dataclasses.replace(cfg.targets, arc_start="tangent"))
    for label, cfg in configs.items():
        world = World(cfg, cache_dir=cache_dir)
        for key in sorted(files):
            with np.load(files[key]) as z:
                nt, seed = int(z["meta"][0]), int(z["meta"][1])
                tt = str(z["target_type"])
            if cfg.pile_key(nt, tt, seed) != key:
                continue
            strands, deepest = embedded_strands(cfg, world.pile(seed, tt, nt))
            rows.append(dict(preset=label, n_targets=nt, target_type=tt, seed=seed, embedded=strands.size,
                             deepest=deepest))
    print(f"MuJoCo {mujoco.__version__}; piles cached in {cache_dir}, judged in their final state")
    print("| preset | targets | piles | with an embedded strand | embedded strands (mean, max) | deepest geometric reading (median, max) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for group in sorted({(r["preset"], r["n_targets"], r["target_type"]) for r in rows}):
        rs = [r for r in rows if (r["preset"], r["n_targets"], r["target_type"]) == group]
        e = np.array([r["embedded"] for r in rs])
        dd = np.array([r["deepest"] for r in rs])
        print(f"| {group[0]} | {group[1]} {group[2]} | {len(rs)} | {int((e > 0).sum())} | {e.mean():.1f}, {e.max()} "
              f"| {np.median(dd):.2f}, {dd.max():.2f} |")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["fast"])
    ap.add_argument("--targets", type=int, nargs="+", default=[30])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--target-types", nargs="+", default=["spiky", "non-spiky"])
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--audit", metavar="DIR", help="judge the piles cached in DIR instead of making piles")
    ap.add_argument("--placed", action="store_true", help="judge the pour's placed strands instead of making piles")
    a = ap.parse_args(argv)
    if a.audit:
        audit(a.presets, a.audit)
        return
    if a.placed:
        placed(a.presets, a.targets, a.seeds, a.target_types)
        return
    rows = pile_table(a.presets, a.targets, a.seeds, a.target_types, a.cache_dir)
    print("\n| preset | targets | piles | healthy | with a threaded strand at the end |")
    print("| --- | --- | ---: | ---: | ---: |")
    for label in a.presets:
        for nt in a.targets:
            for tt in a.target_types:
                rs = [r for r in rows if (r["preset"], r["n_targets"], r["target_type"]) == (label, nt, tt)]
                print(f"| {label} | {nt} {tt} | {len(rs)} | {sum(r['ok'] for r in rs)} | "
                      f"{sum(r['threaded'][-1] > 0 for r in rs)} |")


if __name__ == "__main__":
    main()

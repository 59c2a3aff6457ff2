"""Where a simulation step's time goes, per pick phase, from MuJoCo's own timers.

Run: python benchmarks/step_profile.py [--preset default] [--target-type non-spiky] [--nt 50] [--ng 50]
                                       [--steps 50] [--options] [--root middle|base]

Runs one pick with an observer that saves the state in the middle of each phase, then steps
``--steps`` steps from each saved state and prints ms per step, contacts, constraint rows and
the timers (collision, J M^-1 J' projection, solver).  ``--options`` also times solver options
one at a time (iterations, cone, islands, warm start, integrator, frictionless spike-spike
contacts on a spiky pile) and MuJoCo's engine thread
pool (``mju_threadpool``, 1 and 2 threads) from the approach state.  ``--preset`` may carry
``bench_world.py``'s changes (``default:container.diameter=0.2``).  ``J nnz`` and ``AR nnz``
are the mean non-zeros per constraint row of the Jacobian and of J M^-1 J' (what a PGS sweep
walks), where MuJoCo stores them sparse (``n/a`` where dense).  ``--save-states F`` writes the
four timed states to ``F`` (.npz); ``--load-states F`` times those instead of this run's pick's,
so that two MuJoCo versions (or two machines) are timed from the very same states (the scene
must be the same: preset, counts, target type, ``--root``).
"""
from __future__ import annotations

import argparse
import dataclasses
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
from tangle_gym.world.scene import _SOLVERS  # noqa: E402

T = mujoco.mjtTimer


PHASES = ("drop", "approach", "lift", "hold")


def phase_states(world, pile, params, seed=0):
    """Run one pick; return {phase: (qpos, qvel, mocap_pos, xfrc_applied)} from the middle of each phase."""
    frames = {}

    def obs(phase, scene, data):
        frames.setdefault(phase, []).append((data.qpos.copy(), data.qvel.copy(), data.mocap_pos.copy(),
                                             data.xfrc_applied.copy()))

    res = world.pick(pile, params, seed=seed, observer=obs)
    return {ph: frames[ph][len(frames[ph]) // 2] for ph in PHASES}, res


def time_steps(m, state, steps, threads=0, hook=None):
    """Step ``steps`` steps of ``m`` from ``state``.  Returns (ms a step, the data, {timer: ms a call}).

    ``hook(m, d)``, where given, runs before every step and its time counts."""
    d = mujoco.MjData(m)
    if threads:
        mujoco.mju_threadpool(d, threads)  # MuJoCo's engine-internal pool (collision, islands)
    d.qpos[:], d.qvel[:], d.mocap_pos[:], d.xfrc_applied[:] = state
    mujoco.mj_forward(m, d)
    for t in d.timer:
        t.duration, t.number = 0, 0
    t0 = time.perf_counter()
    if hook is None:
        mujoco.mj_step(m, d, nstep=steps)
    else:
        for _ in range(steps):
            hook(m, d)
            mujoco.mj_step(m, d)
    ms = (time.perf_counter() - t0) / steps * 1000
    per = {k: d.timer[int(getattr(T, k))].duration / max(d.timer[int(getattr(T, k))].number, 1) * 1000
           for k in ("mjTIMER_POS_COLLISION", "mjTIMER_POS_PROJECT", "mjTIMER_CONSTRAINT")}
    return ms, d, per


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--target-type", default="non-spiky")
    ap.add_argument("--nt", type=int, default=50)
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--options", action="store_true")
    ap.add_argument("--save-states", default=None, help="write the timed states to this .npz")
    ap.add_argument("--load-states", default=None, help="time the states of this .npz (from --save-states)")
    ap.add_argument("--root", choices=("middle", "base"), default=None,
                    help="which strand link carries the free joint (default: the preset's)")
    a = ap.parse_args(argv)
    cfg = preset_config(a.preset)
    if a.root:
        cfg = cfg.replace(targets=dataclasses.replace(cfg.targets, root=a.root))
    w = World(cfg)
    pile = w.pile(0, a.target_type, a.nt)
    params = PickParams(GrainSpec(4), grain_count=a.ng)
    scene = w.scene(pile, params)
    m = scene.model
    if a.load_states:
        with np.load(a.load_states) as z:
            if tuple(z["shape"]) != (m.nq, m.nv, m.nmocap):
                raise SystemExit(f"{a.load_states}: states of another scene (nq, nv, nmocap = {tuple(z['shape'])}, "
                                 f"this one {(m.nq, m.nv, m.nmocap)})")
            states = {ph: tuple(z[f"{ph}_{k}"] for k in range(4)) for ph in PHASES}
            source = f"states from {a.load_states} (saved by MuJoCo {z['mujoco']})"
    else:
        states = phase_states(w, pile, params)[0]
        source = "states from the middle of each phase of this run's pick (seed 0)"
    if a.save_states:
        np.savez(a.save_states, shape=np.array([m.nq, m.nv, m.nmocap]), mujoco=mujoco.__version__,
                 **{f"{ph}_{k}": x for ph in PHASES for k, x in enumerate(states[ph])})
    grains, targets = set(scene.grain_geoms.tolist()), set(scene.target_geoms.tolist())

    def kind(g):
        return "grain" if g in grains else "target" if g in targets else "magnet" if g == scene.magnet_geom else "static"

    print(f"command: python benchmarks/step_profile.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"{a.preset}: {a.nt} {a.target_type} targets, {a.ng} type-4 grains, strands rooted at their "
          f"{cfg.targets.root}; bodies {m.nbody}, geoms {m.ngeom}, dofs {m.nv}; MuJoCo {mujoco.__version__}; {source}")
    print(f"{'phase':>9} {'ms/step':>8} {'contacts':>8} {'rows':>6} {'collision':>9} {'projection':>10} {'solver':>7} "
          f"{'J nnz':>6} {'AR nnz':>6}")
    sparse = mujoco.mj_isSparse(m)
    for phase in PHASES:
        st = states[phase]
        ms, d, per = time_steps(m, st, a.steps)
        nnz = [f"{float(x[:d.nefc].mean()):>6.1f}" if sparse and d.nefc else f"{'n/a':>6}"
               for x in (d.efc_J_rownnz, d.efc_AR_rownnz)]
        print(f"{phase:>9} {ms:>8.2f} {d.ncon:>8} {d.nefc:>6} {per['mjTIMER_POS_COLLISION']:>9.2f} "
              f"{per['mjTIMER_POS_PROJECT']:>10.2f} {per['mjTIMER_CONSTRAINT']:>7.2f} {nnz[0]} {nnz[1]}")
        pairs = Counter(tuple(sorted((kind(d.contact.geom1[i]), kind(d.contact.geom2[i])))) for i in range(d.ncon))
        print(f"{'':>9} contacts by pair: " + ", ".join(f"{p[0]}-{p[1]} {n}" for p, n in pairs.most_common()))
    if a.options:
        st = states["approach"]
        time_steps(m, st, a.steps)  # warm-up: the first run from a state is slower (caches), which biased the baseline
        base = time_steps(m, st, a.steps)[0]
        print(f"\nsolver options from one approach state (ms/step; baseline {base:.2f}, same run):")
        D = mujoco.mjtDisableBit
        opts = [(f"iterations {k}", lambda mm, k=k: setattr(mm.opt, "iterations", k)) for k in (5, 10, 20, 40)]
        opts += [("pyramidal cone", lambda mm: setattr(mm.opt, "cone", mujoco.mjtCone.mjCONE_PYRAMIDAL)),
                 ("elliptic cone", lambda mm: setattr(mm.opt, "cone", mujoco.mjtCone.mjCONE_ELLIPTIC)),
                 ("islands off", lambda mm: setattr(mm.opt, "disableflags", mm.opt.disableflags | int(D.mjDSBL_ISLAND))),
                 ("warm start off",
                  lambda mm: setattr(mm.opt, "disableflags", mm.opt.disableflags | int(D.mjDSBL_WARMSTART))),
                 ("Euler", lambda mm: setattr(mm.opt, "integrator", mujoco.mjtIntegrator.mjINT_EULER))]
        # the primal solvers, which MuJoCo 4.1.0 sped up (SIMD, supernodes); the figures for them
        # (Newton about 1 s a step, CG NaN within 0.1 s) are of 4.0.1
        for sol, its in (("Newton", (2, 5)), ("CG", (20, 50))):
            opts += [(f"{sol} {k}", lambda mm, sol=sol, k=k: (setattr(mm.opt, "solver", _SOLVERS[sol]),
                                                              setattr(mm.opt, "iterations", k))) for k in its]
        # frictionless spike-spike contacts (TargetConfig.spike_spike_friction=False, session 33)
        spikes = scene.spike_geoms
        if len(spikes):
            opts.append(("spike-spike condim 1", lambda mm: mm.geom_condim.__setitem__(spikes, 1)))
        for name, f in opts:
            m2 = m.__copy__()
            f(m2)
            ms, d2, _ = time_steps(m2, st, a.steps)
            bad = sum(w.number for w in d2.warning) + int(not np.isfinite(d2.qacc).all())
            print(f"  {name:>16}: {ms:6.2f}  ({ms / base:.2f}x)" + (f"  {bad} warnings / NaN" if bad else ""))
        for n in (1, 2):
            ms = time_steps(m, st, a.steps, threads=n)[0]
            print(f"  {f'thread pool {n}':>16}: {ms:6.2f}  ({ms / base:.2f}x)")


if __name__ == "__main__":
    main()

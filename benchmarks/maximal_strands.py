"""A probe: strands in maximal coordinates (a free body a link, joined by equality constraints).

Run: python benchmarks/maximal_strands.py [--preset default] [--target-type spiky] [--nt 50] [--ng 50]
                                          [--steps 50] [--repeats 3] [--cache-dir DIR]

Every strand of the world is a chain of capsule links joined by ball joints (reduced, or
generalised, coordinates: MuJoCo's own choice).  The other way to build a chain is a free body a
link, with a ``connect`` equality constraint (3 rows) at each joint, and the bending spring as a soft
``weld`` (6 more rows).  That makes the mass matrix block-diagonal (each contact row of
J M^-1 J' then couples only with the rows of the same two bodies, not with a whole tree), at the
price of 3 to 9 constraint rows a joint that PGS must solve with the contacts.

The probe builds that twin of the pick scene from the same geoms (same contact groups, friction,
solref; adjacent links excluded from colliding, as MuJoCo excludes a parent and its child), runs
one pick of the world to save a state from the middle of each phase, maps each state onto the
twin (every link's pose and velocity), and times ``mj_step`` from it in both models, with
MuJoCo's timers.  It also reports how far the twin's joints have come apart after those steps
(``gap``, the largest distance between the two sides of a joint, in mm), which is what PGS at the
preset's iterations leaves unconverged.

Three twins, each link's rotation carrying the ball joints' armature: ``connect`` (joints only,
no bending spring: a lower bound on the twin's cost, though its strands go slack and lose
contacts), ``connect+weld`` (a soft weld at each joint for the bending stiffness; its time
constant is the bending's, ``sqrt(I / k)`` with the link's inertia and the armature, at least
MuJoCo's 2 steps) and ``connect+explicit`` (the bending springs as torques computed in NumPy
before each step, :class:`ExplicitBending`, their time included).  None is calibrated against
the strand mechanics: if even ``connect`` is not much cheaper a step than the reduced chains,
the idea is not worth building (docs/performance.md, session 47).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402
from step_profile import PHASES, phase_states, time_steps  # noqa: E402

from tangle_gym.geometry import GrainSpec  # noqa: E402
from tangle_gym.world import PickParams, World  # noqa: E402
from tangle_gym.world.scene import _add_container, _add_grain, _add_magnet, new_spec  # noqa: E402



def joint_spring(scene):
    """The world's strand joint stiffness k (N m/rad) and damping b (N m s/rad), from its compiled model."""
    m0 = scene.model
    b = next(int(x) for x in scene.target_bodies.ravel() if m0.body_parentid[x] != 0)  # a jointed link
    j = m0.body_jntadr[b]
    return float(m0.jnt_stiffness[j]), float(m0.dof_damping[m0.jnt_dofadr[j]])


def build_twin(scene, bending: bool):
    """The scene with every strand link a free body.  Returns (model, link body ids (N_t, n_links))."""
    m0, cfg = scene.model, scene.cfg
    d0 = mujoco.MjData(m0)  # qpos0: every strand at its root, in its rest shape
    mujoco.mj_kinematics(m0, d0)
    spec = new_spec(cfg)
    names = []
    for i, chain in enumerate(scene.target_bodies):
        for j, b in enumerate(chain):
            name = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_BODY, int(b))
            names.append(name)
            body = spec.worldbody.add_body(name=name, pos=d0.xpos[b].tolist(), quat=d0.xquat[b].tolist())
            body.add_freejoint(name=f"{name}_free")
            for g in range(m0.body_geomadr[b], m0.body_geomadr[b] + m0.body_geomnum[b]):
                ng = body.add_geom(type=mujoco.mjtGeom(m0.geom_type[g]), size=m0.geom_size[g].tolist(),
                                   pos=m0.geom_pos[g].tolist(), quat=m0.geom_quat[g].tolist(),
                                   density=cfg.targets.density, rgba=m0.geom_rgba[g].tolist())
                ng.contype, ng.conaffinity = int(m0.geom_contype[g]), int(m0.geom_conaffinity[g])
                ng.condim, ng.priority = int(m0.geom_condim[g]), int(m0.geom_priority[g])
                ng.friction = m0.geom_friction[g].tolist()
                ng.solref, ng.solimp = m0.geom_solref[g].tolist(), m0.geom_solimp[g].tolist()
                ng.margin, ng.gap = float(m0.geom_margin[g]), float(m0.geom_gap[g])
    tc = cfg.targets
    k = joint_spring(scene)[0]
    for chain in scene.target_bodies:
        for b in chain:
            p = int(m0.body_parentid[b])
            if p == 0:
                continue
            child, parent = (mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_BODY, int(x)) for x in (b, p))
            spec.add_exclude(bodyname1=parent, bodyname2=child)
            eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_CONNECT, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                   name1=child, name2=parent)
            data = np.zeros(len(eq.data))
            # the ball joint's centre is the child's frame origin; the anchor on the parent is the
            # same point at qpos0 (the child's frame in the parent's)
            data[3:6] = m0.body_pos[b]
            eq.data = data.tolist()
            eq.solref, eq.solimp = list(cfg.solver.solref), list(cfg.solver.solimp)
            if bending:
                inertia = float(m0.body_inertia[b].max()) + tc.armature
                tau = max(float(np.sqrt(inertia / k)), 2 * cfg.solver.timestep)
                w = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                      name1=child, name2=parent)
                data = np.zeros(len(w.data))
                data[10] = 1.0  # torquescale; relpose's quaternion zero: the relative pose at qpos0
                w.data = data.tolist()
                w.solref, w.solimp = [tau, 1.0], [0.5, 0.5, 0.001, 0.5, 2.0]
    for i, gs in enumerate(scene.grain_specs):
        _add_grain(spec, cfg, i, gs)
    if scene.magnet_mocap >= 0:
        _add_magnet(spec, cfg)
    _add_container(spec, cfg, scene.wall_thickness)
    spec.memory = int(64e6 + 1e5 * (len(names) + len(scene.grain_specs)) * (3 if bending else 2))
    m = spec.compile()
    m.opt.iterations = m0.opt.iterations
    ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]).reshape(scene.target_bodies.shape)
    # the ball joints' armature (150x a link's own inertia at 10 links) is most of a link's rotational
    # inertia in the world: give each link's rotation the same (a free joint's last three dofs)
    rot = m.jnt_dofadr[m.body_jntadr[ids.ravel()]][:, None] + np.arange(3, 6)
    m.dof_armature[rot.ravel()] = tc.armature
    mujoco.mj_setConst(m, mujoco.MjData(m))
    return m, ids


def map_state(scene, m, ids, state):
    """The twin's (qpos, qvel, mocap_pos, xfrc_applied) for a state of the world's scene."""
    m0 = scene.model
    d0 = mujoco.MjData(m0)
    d0.qpos[:], d0.qvel[:], d0.mocap_pos[:], d0.xfrc_applied[:] = state
    mujoco.mj_forward(m0, d0)
    qpos, qvel, xfrc = np.zeros(m.nq), np.zeros(m.nv), np.zeros((m.nbody, 6))
    v6 = np.zeros(6)
    for b in range(1, m0.nbody):
        name = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_BODY, b)
        b1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        xfrc[b1] = d0.xfrc_applied[b]
        if m.body_jntnum[b1] == 0:
            continue
        qa, da = m.jnt_qposadr[m.body_jntadr[b1]], m.jnt_dofadr[m.body_jntadr[b1]]
        qpos[qa:qa + 3], qpos[qa + 3:qa + 7] = d0.xpos[b], d0.xquat[b]
        # (angular, linear) in the world's axes, the linear velocity at the body's centre of mass (xipos);
        # a free joint's linear velocity is that of the body frame's origin (xpos)
        mujoco.mj_objectVelocity(m0, d0, mujoco.mjtObj.mjOBJ_BODY, b, v6, 0)
        qvel[da:da + 3] = v6[3:] + np.cross(v6[:3], d0.xpos[b] - d0.xipos[b])
        qvel[da + 3:da + 6] = d0.xmat[b].reshape(3, 3).T @ v6[:3]  # a free joint's angular velocity is local
    return qpos, qvel, state[2].copy(), xfrc


class ExplicitBending:
    """Bending springs of the twin's joints as torques, applied through ``xfrc_applied`` before each step.

    Each joint (child link c, parent link p) pulls the child back to its rest orientation relative
    to the parent: torque on the child ``-k R_p R_0 log(R_0' R_p' R_c) - b (w_c - w_p)`` (world
    axes; ``R_0`` the rest relative rotation, ``k`` the world's joint stiffness, ``b = k *
    damping_time``), the opposite on the parent.  Explicit, like MuJoCo's own joint springs, and
    stable for the same reason: the links carry the joints' armature.
    """

    def __init__(self, scene, m, ids):
        m0 = scene.model
        self.k, self.b = joint_spring(scene)
        d0 = mujoco.MjData(m0)
        mujoco.mj_kinematics(m0, d0)
        pairs = [(ids[i, j], ids[i, list(chain).index(m0.body_parentid[b])])
                 for i, chain in enumerate(scene.target_bodies) for j, b in enumerate(chain)
                 if m0.body_parentid[b] != 0]
        self.c, self.p = (np.array(x) for x in zip(*pairs))
        R = lambda ids0: d0.xmat[ids0].reshape(-1, 3, 3)  # noqa: E731
        cr = [scene.target_bodies.ravel()[list(ids.ravel()).index(x)] for x in self.c]
        pr = [scene.target_bodies.ravel()[list(ids.ravel()).index(x)] for x in self.p]
        self.R0 = np.transpose(R(pr), (0, 2, 1)) @ R(cr)  # rest relative rotations
        self.dof = m.jnt_dofadr[m.body_jntadr]
        self.base = None

    def __call__(self, m, d):
        if self.base is None:
            self.base = d.xfrc_applied.copy()
        Rc, Rp = d.xmat[self.c].reshape(-1, 3, 3), d.xmat[self.p].reshape(-1, 3, 3)
        F = Rp @ self.R0
        E = np.transpose(F, (0, 2, 1)) @ Rc
        cos = np.clip((np.trace(E, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
        ang = np.arccos(cos)
        vee = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], axis=1)
        s = np.sin(ang)
        scale = np.where(s > 1e-9, ang / (2 * np.maximum(s, 1e-12)), 0.5)
        rotvec = (F @ (vee * scale[:, None])[..., None])[..., 0]
        wloc = lambda ids0: d.qvel[self.dof[ids0][:, None] + np.arange(3, 6)]  # noqa: E731
        wc = (Rc @ wloc(self.c)[..., None])[..., 0]
        wp = (Rp @ wloc(self.p)[..., None])[..., 0]
        tau = -self.k * rotvec - self.b * (wc - wp)
        x = self.base.copy()
        np.add.at(x[:, 3:6], self.c, tau)
        np.add.at(x[:, 3:6], self.p, -tau)
        d.xfrc_applied[:] = x


def timed(m, state, steps, hook=None):
    """:func:`step_profile.time_steps` with a fresh hook from ``hook()`` (its time counts).  Returns
    (ms a step, the data, [collision, projection, solver] ms a call, warnings + non-finite qacc)."""
    ms, d, per = time_steps(m, state, steps, hook=None if hook is None else hook())
    bad = sum(w.number for w in d.warning) + int(not np.isfinite(d.qacc).all())
    return ms, d, list(per.values()), bad


def joint_gap(m, d, m0, ids):
    """Largest distance (m) between a joint's two sides in the twin (0 for the reduced world)."""
    if m is m0:
        return 0.0
    gap = 0.0
    for e in range(m.neq):
        if m.eq_type[e] != mujoco.mjtEq.mjEQ_CONNECT:
            continue
        b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
        p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ m.eq_data[e, 0:3]
        p2 = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e, 3:6]
        gap = max(gap, float(np.linalg.norm(p1 - p2)))
    return gap


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--target-type", default="spiky")
    ap.add_argument("--nt", type=int, default=50)
    ap.add_argument("--ng", type=int, default=50)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cache-dir", default=None)
    a = ap.parse_args(argv)
    print(f"command: python benchmarks/maximal_strands.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    cfg = preset_config(a.preset)
    w = World(cfg, cache_dir=a.cache_dir) if a.cache_dir else World(cfg)
    pile = w.pile(0, a.target_type, a.nt)
    params = PickParams(GrainSpec(4), grain_count=a.ng)
    scene = w.scene(pile, params)
    states, res = phase_states(w, pile, params)
    m0 = scene.model
    twins = {"reduced (the world)": (m0, None, None)}
    for label, bending in (("connect", False), ("connect+weld", True)):
        twins[label] = (*build_twin(scene, bending), None)
    m1, ids1, _ = twins["connect"]
    twins["connect+explicit"] = (m1, ids1, lambda: ExplicitBending(scene, m1, ids1))
    print(f"{a.preset}: {a.nt} {a.target_type} targets of {cfg.targets.n_links} links, {a.ng} type-4 grains, "
          f"MuJoCo {mujoco.__version__}, PGS {m0.opt.iterations} iterations; the pick of seed 0 picked "
          f"{res.n_picked}; {a.steps} steps from the middle of each phase, median of {a.repeats}")
    for label, (m, _, hook) in twins.items():
        print(f"  {label}: dofs {m.nv}, equality constraints {m.neq}" + (", bending as torques" if hook else ""))
    print(f"{'phase':>9} {'model':>20} {'ms/step':>8} {'x reduced':>9} {'contacts':>8} {'rows':>6} {'collision':>9} "
          f"{'projection':>10} {'solver':>7} {'AR nnz':>6} {'gap mm':>7} {'warn':>4}")
    for phase in PHASES:
        base = None
        for label, (m, ids, hook) in twins.items():
            st = states[phase] if ids is None else map_state(scene, m, ids, states[phase])
            timed(m, st, 5, hook)  # warm-up: the first run from a state is slower (caches)
            runs = [timed(m, st, a.steps, hook) for _ in range(a.repeats)]
            ms = float(np.median([r[0] for r in runs]))
            _, d, per, bad = runs[-1]
            base = ms if base is None else base
            nnz = float(d.efc_AR_rownnz[:d.nefc].mean()) if mujoco.mj_isSparse(m) and d.nefc else float("nan")
            print(f"{phase:>9} {label:>20} {ms:>8.2f} {ms / base:>9.2f} {d.ncon:>8} {d.nefc:>6} {per[0]:>9.2f} "
                  f"{per[1]:>10.2f} {per[2]:>7.2f} {nnz:>6.1f} {joint_gap(m, d, m0, ids) * 1e3:>7.3f} {bad:>4}")


if __name__ == "__main__":
    main()

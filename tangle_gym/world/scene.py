"""Scene building with ``mujoco.MjSpec``: floor, container, grains, targets, magnet.

A scene holds only what it needs: a target pile needs targets and the
container; a packing scene grains and the container; a picking scene all of
them.  Bodies are added in a fixed order (targets, then grains, then the
magnet and container carriers) so that the targets' ``qpos`` is a prefix and a
cached settled pile can be copied into any scene with the same targets.

Contact filtering (``contype``/``conaffinity`` bits; a pair collides when
``ct1 & ca2 or ct2 & ca1``):

=========  ====  ======================  =====
group      bit   collides with           note
=========  ====  ======================  =====
static     1     grains, targets         floor, container staves
grains     2     everything
targets    4     static, grains, targets, magnet
magnet     8     grains, targets
=========  ====  ======================  =====

Segments of one grain are geoms of one body (no self-contact); adjacent strand
links are parent and child (MuJoCo filters them).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..geometry import GrainSpec
from .config import WorldConfig

__all__ = ["CAMERAS", "OFFSCREEN", "TARGET_TYPES", "Scene", "build_scene", "hourglass", "target_root"]

TARGET_TYPES = ("non-spiky", "spiky")
#: the named cameras of every scene, and the largest image (width, height; pixels) it renders offscreen
CAMERAS = ("side", "top")
OFFSCREEN = (640, 480)

STATIC, GRAIN, TARGET, MAGNET = 1, 2, 4, 8
_AFFINITY = {
    STATIC: GRAIN | TARGET,
    GRAIN: STATIC | GRAIN | TARGET | MAGNET,
    TARGET: STATIC | GRAIN | TARGET | MAGNET,
    MAGNET: GRAIN | TARGET,
}

_SOLVERS = {"PGS": mujoco.mjtSolver.mjSOL_PGS, "CG": mujoco.mjtSolver.mjSOL_CG, "Newton": mujoco.mjtSolver.mjSOL_NEWTON}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER, "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST, "RK4": mujoco.mjtIntegrator.mjINT_RK4,
}


@dataclass
class Scene:
    """A compiled scene and the indices the protocol needs.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        cfg: the :class:`WorldConfig` it was built from.
        grain_specs: one :class:`GrainSpec` per grain body.
        target_type: ``"non-spiky"``, ``"spiky"`` or None (no targets).
        grain_body: (N_g,) body ids of the grains.
        grain_qadr: (N_g,) qpos address of each grain's free joint.
        grain_dadr: (N_g,) qvel address of each grain's free joint.
        grain_local_vertices: list of (V_i, 3) centre-line vertices in the grain body frame.
        target_bodies: (N_t, n_links) body ids in link order, link 0 at the strand's base
            (the free joint is on link :func:`target_root`).
        n_target_qpos: length of the targets' qpos prefix.
        n_target_qvel: length of the targets' qvel prefix.
        magnet_mocap: mocap index of the magnet carrier (-1 if absent).
        container_mocap: mocap index of the container carrier.
        magnet_geom: geom id of the magnet disk (-1 if absent).
        lid_mocap: mocap index of an hourglass's lid (-1 if absent).
    """

    model: mujoco.MjModel
    cfg: WorldConfig
    grain_specs: list
    target_type: str | None
    grain_body: np.ndarray
    grain_qadr: np.ndarray
    grain_dadr: np.ndarray
    grain_local_vertices: list
    target_bodies: np.ndarray
    n_target_qpos: int
    n_target_qvel: int
    magnet_mocap: int
    container_mocap: int
    magnet_geom: int
    grain_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    target_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    lid_mocap: int = -1
    #: m, the thickness of the container's staves (``ContainerConfig.wall``)
    wall_thickness: float = 0.0

    @property
    def n_grains(self) -> int:
        return len(self.grain_body)

    @property
    def n_targets(self) -> int:
        return len(self.target_bodies)

    @property
    def spike_geoms(self) -> np.ndarray:
        """Geom ids of the spikes of spiky strands (a stem link's geoms after its first, its
        capsule), shape (n,); empty for non-spiky strands."""
        first = self.model.body_geomadr[self.model.geom_bodyid[self.target_geoms]]
        return self.target_geoms[self.target_geoms != first]

    @property
    def grain_masses(self) -> np.ndarray:
        return self.model.body_mass[self.grain_body].copy()

    @property
    def ferromagnetic(self) -> np.ndarray:
        return np.array([s.material.ferromagnetic for s in self.grain_specs], dtype=bool)


def _set_contact(geom, group: int, cfg: WorldConfig, friction: float, torsional: float = 0.0, rolling: float = 0.0):
    if cfg.solver.contact_filter:
        geom.contype = group
        geom.conaffinity = _AFFINITY[group]
    else:  # naive build: everything collides with everything
        geom.contype = geom.conaffinity = 1
    # condim 3 (sliding friction only) unless asked for torsional or rolling friction; a pair
    # takes the larger condim and, component by component, the larger friction of its two geoms,
    # so the unused components are 0 here (MuJoCo's defaults, 0.005 and 0.0001 m, would add
    # themselves to the pairs of a condim-6 grain)
    geom.condim = 6 if torsional or rolling else 3
    geom.friction = [friction, torsional, rolling]
    geom.solref = list(cfg.solver.solref)
    geom.solimp = list(cfg.solver.solimp)
    geom.margin = cfg.solver.margin


def _add_staves(body, cfg: WorldConfig, r_in: float, z0: float, height: float, n: int, name: str, friction: float,
                thickness: float | None = None):
    """A cylindrical wall of ``n`` boxes tangent to the inner radius ``r_in``, from z0 to z0 + height,
    ``thickness`` thick (m; None: the container's ``wall_thickness``)."""
    t = cfg.container.wall_thickness if thickness is None else thickness
    half_w = (r_in + t) * np.tan(np.pi / n) + 1e-4  # wide enough to close the gaps
    for k in range(n):
        a = 2 * np.pi * k / n
        g = body.add_geom(name=f"{name}{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[t / 2, half_w, height / 2],
                          pos=[(r_in + t / 2) * np.cos(a), (r_in + t / 2) * np.sin(a), z0 + height / 2],
                          quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)], rgba=[0.6, 0.6, 0.7, 0.25])
        _set_contact(g, STATIC, cfg, friction)


def _add_plate_with_hole(body, cfg: WorldConfig, r_hole: float, r_out: float, z: float, n: int, name: str,
                         friction: float):
    """A horizontal plate (top face at z) from radius r_hole (an n-gon of that inradius) to r_out."""
    t = cfg.container.wall_thickness
    half_w = r_out * np.tan(np.pi / n) + 1e-4
    for k in range(n):
        a = 2 * np.pi * k / n
        rc = (r_hole + r_out) / 2
        g = body.add_geom(name=f"{name}{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[(r_out - r_hole) / 2, half_w, t / 2],
                          pos=[rc * np.cos(a), rc * np.sin(a), z - t / 2], quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)],
                          rgba=[0.6, 0.6, 0.7, 0.35])
        _set_contact(g, STATIC, cfg, friction)


def _add_container(spec: mujoco.MjSpec, cfg: WorldConfig, wall: float | None = None):
    c = cfg.container
    body = spec.worldbody.add_body(name="container", mocap=True)
    r_in = c.diameter / 2
    t = c.wall_thickness
    floor = body.add_geom(name="container_floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[r_in + t, t / 2, 0], pos=[0, 0, -t / 2], rgba=[0.55, 0.55, 0.6, 1])
    _set_contact(floor, STATIC, cfg, c.friction)
    _add_staves(body, cfg, r_in, 0.0, c.height, c.n_staves, "stave", c.friction, thickness=wall)


def hourglass(d_c: float, d_h: float, h_upper: float, h_lower: float, funnel_length: float):
    """A container builder for :func:`build_scene`: an hourglass (paper 2.1.3).

    A lower chamber (floor at z = 0, diameter ``d_c``, height ``h_lower``) under a plate with a
    hole of diameter ``d_h``, a funnel tube of that diameter and length ``funnel_length``, a
    second plate and the upper chamber (diameter ``d_c``, height ``h_upper``).  A mocap ``lid``
    closes the funnel's top; move it away to open.  All in metres.
    """
    if not (0 < d_h < d_c and h_upper > 0 and h_lower > 0 and funnel_length >= 0):
        raise ValueError("hourglass needs 0 < d_h < d_c and positive heights")

    def add(spec, cfg):
        c = cfg.container
        t = c.wall_thickness
        body = spec.worldbody.add_body(name="container", mocap=True)
        floor = body.add_geom(name="container_floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                              size=[d_c / 2 + t, t / 2, 0], pos=[0, 0, -t / 2], rgba=[0.55, 0.55, 0.6, 1])
        _set_contact(floor, STATIC, cfg, c.friction)
        _add_staves(body, cfg, d_c / 2, 0.0, h_lower, c.n_staves, "lower", c.friction)
        _add_plate_with_hole(body, cfg, d_h / 2, d_c / 2 + t, h_lower, c.n_staves, "plate_low", c.friction)
        if funnel_length > 0:
            _add_staves(body, cfg, d_h / 2, h_lower, funnel_length, 16, "funnel", c.friction)
        z_top = h_lower + funnel_length
        _add_plate_with_hole(body, cfg, d_h / 2, d_c / 2 + t, z_top + t, c.n_staves, "plate_up", c.friction)
        _add_staves(body, cfg, d_c / 2, z_top, h_upper, c.n_staves, "upper", c.friction)
        lid = spec.worldbody.add_body(name="lid", mocap=True, pos=[0, 0, z_top + t / 2])
        g = lid.add_geom(name="lid_disk", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[d_h / 2 + t, t / 2, 0],
                         rgba=[0.7, 0.5, 0.2, 0.8])
        _set_contact(g, STATIC, cfg, c.friction)

    add.floor_of_upper = lambda cfg: h_lower + funnel_length + cfg.container.wall_thickness
    add.z_escape = h_lower
    return add


def target_root(cfg: WorldConfig, clamped: bool = False) -> int:
    """Index of the link that carries a strand's free joint: the middle one
    (``TargetConfig.root == "middle"``) or link 0 (``"base"``).

    Rooting the chain in the middle halves the depth of the kinematic tree (two
    branches of about n_links / 2), which shortens the rows of J M^-1 J' and the
    factorisation of M: the same mechanical system, cheaper per step.  A clamped
    (validation) strand is rooted at its clamped end, link 0.
    """
    return 0 if clamped or cfg.targets.root == "base" else cfg.targets.n_links // 2


def _add_target(spec, cfg: WorldConfig, i: int, spiky: bool, clamped: bool = False):
    """One strand: ``n_links`` capsule links, link 0 at its base.  Returns the bodies in link order.

    The root link (:func:`target_root`) holds the free joint; links towards the tip are
    children with their frame at their start (x along the strand), links towards the
    base are children with their frame at their end, turned by pi about z (x pointing
    back towards the base).  Each joint's frame turns by the rest rotation (forward:
    q, backward: Rz(pi) q^-1 Rz(pi)), so that joint quaternion identity is the rest shape,
    which is also the ball joints' spring reference (qpos0).  Clamped strands are straight.
    """
    tc = cfg.targets
    l = tc.link_length
    r = tc.thickness / 2
    k_bend = (tc.spiky_bending_stiffness if spiky else tc.bending_stiffness) / l
    ang = np.deg2rad(tc.spike_angle_deg)
    sites = {}
    for j, u, k in tc.spike_sites():
        sites.setdefault(j, []).append((u, k))
    q = np.array([1.0, 0.0, 0.0, 0.0]) if clamped else tc.rest_rotation(i, spiky)
    q_inv = q * [1, -1, -1, -1]
    rz = np.array([0.0, 0.0, 0.0, 1.0])  # pi about z

    def mul(a, b):
        out = np.empty(4)
        mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
        return out

    q_back = mul(mul(rz, q_inv), rz)
    root = target_root(cfg, clamped)
    bodies = [None] * tc.n_links

    def add(parent, j, pos, quat, backward):
        body = parent.add_body(name=f"t{i}_{j}", pos=list(pos), quat=list(quat))
        if j == root:
            if not clamped:  # a clamped strand's root is welded to the world (validation scenes)
                body.add_freejoint(name=f"t{i}_free")
        else:
            jt = body.add_joint(name=f"t{i}_j{j}", type=mujoco.mjtJoint.mjJNT_BALL)
            jt.stiffness = [k_bend, 0.0, 0.0] if np.ndim(jt.stiffness) else k_bend
            jt.damping = [k_bend * tc.damping_time, 0.0, 0.0] if np.ndim(jt.damping) else k_bend * tc.damping_time
            jt.armature = tc.armature
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, l, 0, 0], size=[r, 0, 0],
                          density=tc.density, rgba=[0.2, 0.65, 0.25, 1] if spiky else [0.85, 0.75, 0.45, 1])
        _set_contact(g, TARGET, cfg, tc.friction)
        for u, k in (sites.get(j, ()) if spiky else ()):
            # one spike each side, alternating around the stem, pointing towards the tip
            phi = np.pi / 2 * (k % 4)
            flip = -1.0 if backward else 1.0  # a backward frame has x and y reversed
            for side in (+1, -1):
                d = np.array([flip * np.cos(ang), flip * side * np.sin(ang) * np.cos(phi),
                              side * np.sin(ang) * np.sin(phi)])
                # a backward frame starts at the link's tip end
                p0 = np.array([l * ((1 - u) if backward else u), 0, 0])
                sg = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                   fromto=np.concatenate([p0, p0 + tc.spike_length * d]).tolist(),
                                   size=[tc.spike_thickness / 2, 0, 0], density=tc.density,
                                   rgba=[0.25, 0.55, 0.2, 1])
                _set_contact(sg, TARGET, cfg, tc.friction)
                if not tc.spike_spike_friction:
                    sg.condim = 1  # a pair takes the larger condim: only spike-spike contacts lose friction
        bodies[j] = body
        return body

    parent = add(spec.worldbody, root, [0, 0, 0], [1, 0, 0, 0], False)
    top = parent
    for j in range(root + 1, tc.n_links):
        parent = add(parent, j, [l, 0, 0], q, False)
    parent = top
    for j in range(root - 1, -1, -1):
        parent = add(parent, j, [0, 0, 0] if j == root - 1 else [l, 0, 0],
                     mul(q_inv, rz) if j == root - 1 else q_back, True)
    return bodies


def _grain_friction(gs: GrainSpec) -> tuple:
    m = gs.material
    return m.friction, m.torsional_friction, m.rolling_friction


def bead_centres(v: np.ndarray, r: float) -> np.ndarray:
    """(K, 3) sphere centres of a bead grain: along each segment of the centre line ``v`` (V, 3),
    from vertex to vertex, at most ``r`` apart (the corner vertices once)."""
    pts = [v[:1]]
    for a, b in zip(v[:-1], v[1:]):
        n = int(np.ceil(np.linalg.norm(b - a) / r))
        pts.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(pts)


def _add_grain(spec, cfg: WorldConfig, i: int, gs: GrainSpec):
    v2 = gs.vertices()
    v = np.column_stack([v2 - v2.mean(axis=0), np.zeros(len(v2))])
    body = spec.worldbody.add_body(name=f"g{i}")
    body.add_freejoint(name=f"g{i}_free")
    r = gs.thickness / 2
    if gs.cross_section == "beads":
        centres = bead_centres(v, r)
        # the spheres overlap: scale the density so that the grain weighs what its round segments do
        rho = gs.material.density * gs.volume / (len(centres) * 4 / 3 * np.pi * r**3)
        for c in centres:
            g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=c.tolist(), size=[r, 0, 0], density=rho,
                              rgba=[0.35, 0.4, 0.5, 1])
            _set_contact(g, GRAIN, cfg, *_grain_friction(gs))
        return body, v
    for k in range(len(v) - 1):
        if gs.cross_section == "round":
            g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=np.concatenate([v[k], v[k + 1]]).tolist(),
                              size=[r, 0, 0], density=gs.material.density, rgba=[0.35, 0.4, 0.5, 1])
        else:
            mid = (v[k] + v[k + 1]) / 2
            d = v[k + 1] - v[k]
            half = [abs(d[0]) / 2 + r if abs(d[0]) > 0 else r, abs(d[1]) / 2 + r if abs(d[1]) > 0 else r, r]
            g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=mid.tolist(), size=half,
                              density=gs.material.density, rgba=[0.35, 0.4, 0.5, 1])
        _set_contact(g, GRAIN, cfg, *_grain_friction(gs))
    return body, v


def _add_magnet(spec, cfg: WorldConfig):
    m = cfg.magnet
    body = spec.worldbody.add_body(name="magnet", mocap=True, pos=[0, 0, cfg.health.world_height * 0.8])
    g = body.add_geom(name="magnet_disk", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[m.radius, m.thickness / 2, 0],
                      pos=[0, 0, m.thickness / 2], rgba=[0.7, 0.2, 0.2, 0.9])
    _set_contact(g, MAGNET, cfg, 0.5)


def new_spec(cfg: WorldConfig) -> mujoco.MjSpec:
    """An empty ``MjSpec`` with the config's numerics, a floor, a light and the cameras."""
    spec = mujoco.MjSpec()
    spec.modelname = "tangle"
    o = spec.option
    sc = cfg.solver
    o.timestep = sc.timestep
    o.solver = _SOLVERS[sc.solver]
    o.iterations = sc.iterations
    o.cone = _CONES[sc.cone]
    o.impratio = sc.impratio
    o.noslip_iterations = sc.noslip_iterations
    o.integrator = _INTEGRATORS[sc.integrator]
    o.gravity = [0, 0, -sc.gravity]
    if sc.sleep:
        o.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.visual.global_.offwidth, spec.visual.global_.offheight = OFFSCREEN
    spec.stat.extent = 0.3
    spec.stat.center = [0, 0, 0.05]

    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.5, 0.5, 0.01],
                                    rgba=[0.85, 0.85, 0.85, 1], pos=[0, 0, -cfg.container.wall_thickness])
    _set_contact(floor, STATIC, cfg, 0.5)
    spec.worldbody.add_light(pos=[0, -0.3, 0.6], dir=[0, 0.5, -1])
    side, top = CAMERAS
    spec.worldbody.add_camera(name=side, pos=[0, -0.32, 0.22], xyaxes=[1, 0, 0, 0, 0.55, 0.83])
    spec.worldbody.add_camera(name=top, pos=[0, 0, 0.45], xyaxes=[1, 0, 0, 0, 1, 0])

    return spec


def build_scene(cfg: WorldConfig, grain_specs=(), n_targets: int = 0, target_type: str | None = "non-spiky",
                magnet: bool = False, container=None) -> Scene:
    """Build and compile a scene.

    Args:
        cfg: world constants (see :mod:`tangle_gym.world.config`).
        grain_specs: sequence of :class:`GrainSpec`, one per grain body.
        n_targets: number of target strands.
        target_type: ``"non-spiky"`` or ``"spiky"`` (ignored without targets).
        magnet: add the electromagnet.
        container: a container builder ``container(spec, cfg)`` (e.g. :func:`hourglass`);
            None: the config's cylinder.

    Returns:
        :class:`Scene`.  Bodies start at the origin; the protocol places them.
    """
    grain_specs = list(grain_specs)
    if n_targets < 0 or int(n_targets) != n_targets:
        raise ValueError(f"n_targets must be a non-negative integer, got {n_targets!r}")
    if n_targets and target_type not in TARGET_TYPES:
        raise ValueError(f"unknown target type {target_type!r}; known: {TARGET_TYPES}")
    for gs in grain_specs:
        if not isinstance(gs, GrainSpec):
            raise TypeError(f"grain_specs must hold GrainSpec objects, got {type(gs).__name__}")
    spec = new_spec(cfg)
    spiky = target_type == "spiky"
    tb = [_add_target(spec, cfg, i, spiky) for i in range(int(n_targets))]
    gb = [_add_grain(spec, cfg, i, gs) for i, gs in enumerate(grain_specs)]
    if magnet:
        _add_magnet(spec, cfg)
    if container is None:
        wall = cfg.container.wall(n_targets > 0)
        _add_container(spec, cfg, wall)
    else:  # a custom container (the hourglass) builds its staves at ``wall_thickness``
        container(spec, cfg)
        wall = cfg.container.wall_thickness
    n_beads = sum(len(body.geoms) for (body, _), gs in zip(gb, grain_specs) if gs.cross_section == "beads")
    if n_beads:
        # a bead grain lying on a wall makes a contact per sphere: MuJoCo's default arena (16 MB
        # here) overflowed (mjWARN_CNSTRFULL) with 10 type-4 bead grains on a floor (measured)
        spec.memory = int(min(64e6 + 40e3 * n_beads, 1.5e9))
    if n_targets:
        # MuJoCo's own arena size grows with nv^2 (a dense bound): 15 GB of it for 300 reference
        # strands, and 400 failed to compile ("Could not allocate memory"; session 17).  A pile
        # uses about 3 kB a constraint row (data.maxuse_arena over pour, shake and settle: 8.7 MB
        # for 100 fast strands, 4.2 MB for 50 default ones): 100 kB a body is 30x that, with 64 MB
        # on top; the same piles bit for bit.  An
        # overflow would be MuJoCo's mjWARN_CNSTRFULL, which the health report flags
        bodies = int(n_targets) * cfg.targets.n_links + len(gb)
        spec.memory = int(max(spec.memory, 64e6 + 1e5 * bodies))

    model = spec.compile()
    target_ids = np.array([[b.id for b in chain] for chain in tb], dtype=int).reshape(len(tb), cfg.targets.n_links)
    grain_ids = np.array([b.id for b, _ in gb], dtype=int)
    nq_t = 7 * len(tb) + 4 * (cfg.targets.n_links - 1) * len(tb)
    nv_t = 6 * len(tb) + 3 * (cfg.targets.n_links - 1) * len(tb)
    qadr = model.jnt_qposadr[model.body_jntadr[grain_ids]] if len(grain_ids) else np.zeros(0, int)
    dadr = model.jnt_dofadr[model.body_jntadr[grain_ids]] if len(grain_ids) else np.zeros(0, int)
    assert len(qadr) == 0 or qadr.min() >= nq_t
    mag_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "magnet")
    cont_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "container")
    lid_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "lid")
    geom_body = model.geom_bodyid
    return Scene(
        model=model, cfg=cfg, grain_specs=grain_specs, target_type=target_type if n_targets else None,
        grain_body=grain_ids, grain_qadr=np.asarray(qadr, int), grain_dadr=np.asarray(dadr, int),
        grain_local_vertices=[v for _, v in gb], target_bodies=target_ids,
        n_target_qpos=nq_t, n_target_qvel=nv_t,
        magnet_mocap=int(model.body_mocapid[mag_body]) if mag_body >= 0 else -1,
        container_mocap=int(model.body_mocapid[cont_body]),
        magnet_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "magnet_disk"),
        grain_geoms=np.flatnonzero(np.isin(geom_body, grain_ids)),
        target_geoms=np.flatnonzero(np.isin(geom_body, target_ids.ravel())),
        lid_mocap=int(model.body_mocapid[lid_body]) if lid_body >= 0 else -1,
        wall_thickness=wall,
    )

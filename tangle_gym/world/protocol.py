"""The picking protocol: pour, shake, drop, approach, energise, lift, hold, count.

Paper 2.2.1: targets are poured into a 100 mm cylinder and shaken; grains
are poured with random positions and orientations on top; an electromagnet
approaches, stops on full contact, is energised, pulls only the grains and
lifts them with the targets entangled to them.

Two shortcuts keep a pick cheap, both exact or measured:

* the settled target pile (pour + shake + settle) depends on nothing the
  agent chooses, so it is made once per (seed, target type, count, config)
  and cached (:mod:`tangle_gym.world.cache`);
* the grains' free fall from the release height is ballistic (no contacts,
  MuJoCo has no air drag): it is solved analytically and the grains start just
  above the pile with the velocity they would have reached.  Its duration is
  still counted in ``sim_time``.

All times in seconds, lengths in metres.
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import GrainSpec
from .config import MAX_MAGNET_STRENGTH, WorldConfig
from .health import HealthMonitor, HealthReport
from .scene import TARGET_TYPES, Scene, build_scene, target_root

__all__ = ["Pile", "PickParams", "PickResult", "make_pile", "pick", "picked_targets", "on_pile", "remaining_pile", "place_targets",
           "grain_polylines", "pick_scene", "DROP_HEIGHT_RANGE", "ENERGISE_DELAY_RANGE", "DWELL_RANGE",
           "GRAIN_COUNT_RANGE"]

#: Valid ranges of the pick parameters (inclusive).
DROP_HEIGHT_RANGE = (0.0, 0.20)       # m above the pile top (lowest grain point at release)
ENERGISE_DELAY_RANGE = (-0.2, 0.5)    # s relative to full contact; negative: during the approach
DWELL_RANGE = (0.0, 0.5)              # s energised at the pile before the lift starts
GRAIN_COUNT_RANGE = (1, 200)

_SAMPLE_EVERY = 10
_PICK_CLEARANCE = 0.005  # m: a picked target's lowest link is this far above the container rim


@dataclass
class Pile:
    """A settled target pile: the targets' state, ready to copy into a pick scene.

    Attributes:
        n_targets, target_type, seed: what was poured.
        qpos: (n_target_qpos,) targets' joint positions.
        top: pile top height (m): highest target link centre.
        height: mean target link height (m).
        health: :class:`HealthReport` of pour, shake and settle.
        sim_time, wall_time: cost of making it (s).
        key: cache key.
        fingerprint: a hash of ``qpos`` (see the property).
    """

    n_targets: int
    target_type: str
    seed: int
    qpos: np.ndarray
    top: float
    height: float
    health: HealthReport
    sim_time: float
    wall_time: float
    key: str = ""

    @property
    def fingerprint(self) -> str:
        """The first 16 hex digits of the SHA-1 of ``qpos`` (float64 bytes): the same for the same
        settled state, bit for bit.  The cache ``key`` names what was asked for (seed, counts,
        physics); this names what the pour gave, which another machine may not reproduce from the
        same key (session 35), so two results on one pile can be told from two on look-alikes."""
        return hashlib.sha1(np.ascontiguousarray(self.qpos, dtype=np.float64).tobytes()).hexdigest()[:16]


@dataclass(frozen=True)
class PickParams:
    """What the picker chooses (see the module's ``*_RANGE`` constants).

    Attributes:
        grain: the :class:`GrainSpec` (type, size, material) of every grain.
        grain_count: number of grains N_g dropped.
        drop_height: release height of the grains' lowest point above the pile top (m).
        energise_delay: energising time relative to full contact (s); negative
            values energise during the approach, that long before contact.
        dwell: time the energised magnet rests on the pile before lifting (s).
        magnet_strength: pull at contact in grain weights (None: the config's).
    """

    grain: GrainSpec
    grain_count: int = 100
    drop_height: float = 0.10
    energise_delay: float = 0.0
    dwell: float = 0.1
    magnet_strength: float | None = None

    def __post_init__(self):
        if not isinstance(self.grain, GrainSpec):
            raise TypeError(f"grain must be a GrainSpec, got {type(self.grain).__name__}")
        n = self.grain_count
        if isinstance(n, bool) or int(n) != n or not GRAIN_COUNT_RANGE[0] <= n <= GRAIN_COUNT_RANGE[1]:
            raise ValueError(f"grain_count must be an integer in {GRAIN_COUNT_RANGE}, got {n!r}")
        object.__setattr__(self, "grain_count", int(n))
        for name, (lo, hi) in (("drop_height", DROP_HEIGHT_RANGE), ("energise_delay", ENERGISE_DELAY_RANGE),
                               ("dwell", DWELL_RANGE)):
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v!r}")
        if self.magnet_strength is not None and not (
                np.isfinite(self.magnet_strength) and 0 <= self.magnet_strength <= MAX_MAGNET_STRENGTH):
            raise ValueError(f"magnet_strength must be in [0, {MAX_MAGNET_STRENGTH}], got {self.magnet_strength!r}")


@dataclass
class PickResult:
    """Outcome of one pick.

    Attributes:
        picked: (N_t,) bool, targets lifted clear of the pile and container: every link centre
            5 mm above the rim and, by the ``"clear"`` rule of every preset
            (``ProtocolConfig.pick_rule``), touching nothing of the pile (:func:`on_pile`).
        n_picked: picked.sum().
        picking_ratio: n_picked / N_t.
        grains_lifted: ferromagnetic grains above the rim at the end of the hold.
        grains_lost: grains dropped (N_g - grains_lifted).
        health: :class:`HealthReport` of the pick phases (the pile's are in ``pile.health``).
        sim_time: simulated seconds, analytic free fall included.
        wall_time: seconds of wall time for the pick (pile not included).
        phase_times: simulated seconds per phase.
        target_link_pos: (N_t, n_links, 3) final link positions (m).
        grain_pos: (N_g, 3) final grain positions (m).
        rim_height: container rim height (m) used by the pick rule.
        contact_time: simulated time of full contact (s from the start of the approach).
        left_behind: (N_t,) bool, targets frozen (left behind, each with a link below the rim)
            during the lift or the hold (``ProtocolConfig.freeze_left_behind``); never picked.
        on_pile: (N_t,) bool, targets whose links are all above the rim but that still touch
            the pile at the end, lifted or not (:func:`on_pile`): left out of ``picked`` by the
            ``"clear"`` rule, counted by the old ``"rim"`` rule.  ``n_on_pile``: their number.
    """

    picked: np.ndarray
    n_picked: int
    picking_ratio: float
    grains_lifted: int
    grains_lost: int
    health: HealthReport
    sim_time: float
    wall_time: float
    phase_times: dict = field(default_factory=dict)
    target_link_pos: np.ndarray = None
    grain_pos: np.ndarray = None
    rim_height: float = 0.0
    contact_time: float = 0.0
    target_qpos: np.ndarray = None
    final_qpos: np.ndarray = None
    final_mocap: np.ndarray = None
    left_behind: np.ndarray = None
    on_pile: np.ndarray = None
    n_on_pile: int = 0


# ----------------------------------------------------------------------------- placement
def _arc_radii(cfg: WorldConfig) -> np.ndarray:
    L = cfg.targets.length
    r_in = cfg.container.diameter / 2
    r_max = r_in - max(0.006, cfg.targets.spike_length)
    r_min = 1.2 * L / (2 * np.pi)  # with the jitter, no arc closes on itself
    if r_max < r_min:
        return np.array([r_max])
    n = int(np.floor((r_max - r_min) / 0.011)) + 1
    return np.linspace(r_max, r_min, n)


def place_targets(scene: Scene, rng: np.random.Generator, z0: float = 0.004) -> np.ndarray:
    """Initial, non-overlapping target poses for pouring, vectorised.

    Each strand starts as a horizontal circular arc (the chain's joints all turn by
    l / R about the vertical), on concentric radii that fit the container, with random
    radius jitter, start angle, sense, small random out-of-plane waviness, and layers
    stacked upward.  A compact column keeps the pour's impacts slow.  Curled strands
    (``TargetConfig.curl_radius > 0``) start bent away from their rest helix and spring
    back towards it as they fall and settle, which lofts the pile into a loose nest.

    Returns:
        (n_target_qpos,) qpos prefix.
    """
    cfg = scene.cfg
    n = scene.n_targets
    nl = cfg.targets.n_links
    l = cfg.targets.link_length
    radii = _arc_radii(cfg)
    per_layer = len(radii)
    layer = np.arange(n) // per_layer
    ring = np.arange(n) % per_layer
    R = radii[ring] + rng.uniform(-0.0015, 0.0015, n)
    alpha = rng.uniform(0, 2 * np.pi, n)
    sense = rng.choice([-1.0, 1.0], n)
    spiky = scene.target_type == "spiky"
    spikes = 2 * cfg.targets.spike_length * np.sin(np.deg2rad(cfg.targets.spike_angle_deg)) if spiky else 0.0
    spacing = 3.0 * cfg.targets.thickness + spikes  # layers clear of each other, spikes included
    z = z0 + layer * spacing
    start = np.column_stack([R * np.cos(alpha), R * np.sin(alpha), z])
    theta = sense * 2 * np.arcsin(np.clip(l / (2 * R), -1, 1))  # chord turn angle
    # the first link's heading: half a turn past the tangent makes every link a chord of the
    # circle about the axis ("chord"); along the tangent ("tangent", until session 17) the
    # links lie on a circle offset by R sin(theta / 2), partly inside the wall
    psi = alpha + sense * np.pi / 2 + (theta / 2 if cfg.targets.arc_start == "chord" else 0.0)
    pitch = rng.normal(0, 0.005, (n, nl - 1))
    # link j's world orientation (x along the strand) and start point along the arc
    turn = Rotation.from_euler("zy", np.stack([np.repeat(theta[:, None], nl - 1, 1), pitch], -1).reshape(-1, 2))
    turn = [turn[k::nl - 1] for k in range(nl - 1)]
    orient = [Rotation.from_euler("z", psi[:, None])]
    for k in range(nl - 1):
        orient.append(orient[-1] * turn[k])
    starts = [start]
    for k in range(nl - 1):
        starts.append(starts[-1] + orient[k].apply([l, 0.0, 0.0]))
    return _chain_qpos(scene, orient, starts)


def _chain_qpos(scene: Scene, orient: list, starts: list) -> np.ndarray:
    """The targets' qpos prefix that puts link j of every strand at world orientation
    ``orient[j]`` (a Rotation of N_t) with its start at ``starts[j]`` ((N_t, 3)), whatever
    link carries the free joint (see :func:`tangle_gym.world.scene.target_root`)."""
    m = scene.model
    nl = scene.cfg.targets.n_links
    root = target_root(scene.cfg)
    flip = Rotation.from_quat([0.0, 0.0, 0.0, 1.0], scalar_first=True)  # pi about z, as in scene._add_target
    # body frames: links towards the tip start at their start point, links towards the base are
    # flipped (x towards the base)
    body = [orient[j] if j >= root else orient[j] * flip for j in range(nl)]
    q = np.zeros(scene.n_target_qpos)
    tb = scene.target_bodies
    adr = m.jnt_qposadr[m.body_jntadr[tb[:, root]]]
    q[adr[:, None] + np.arange(3)] = starts[root]
    q[adr[:, None] + 3 + np.arange(4)] = body[root].as_quat(scalar_first=True)
    for j in range(nl):
        if j == root:
            continue
        parent = j - 1 if j > root else j + 1
        frame = Rotation.from_quat(m.body_quat[tb[:, j]], scalar_first=True)
        qj = frame.inv() * body[parent].inv() * body[j]
        a = m.jnt_qposadr[m.body_jntadr[tb[:, j]]]
        q[a[:, None] + np.arange(4)] = qj.as_quat(scalar_first=True)
    return q


def _grain_extent(scene: Scene) -> np.ndarray:
    """(N_g,) circumscribed radius of each grain's geometry about its body origin (m)."""
    return np.array([np.linalg.norm(v, axis=1).max() + gs.thickness / 2
                     for v, gs in zip(scene.grain_local_vertices, scene.grain_specs)])


def _place_grains(scene: Scene, rng: np.random.Generator, bottom: float,
                  ext: np.ndarray | None = None, tilt_max_deg: float = 35.0) -> tuple[np.ndarray, np.ndarray]:
    """Random, non-overlapping grain poses in a column whose lowest point is at ``bottom``.

    Grains get uniformly random yaw and a tilt of up to ``tilt_max_deg`` degrees from the
    horizontal (90 or more: uniformly random orientations), in a square grid of cells inside
    the container; cells are filled in random order layer by layer.  Returns (pos (N,3),
    quat (N,4)).
    """
    cfg = scene.cfg
    n = scene.n_grains
    ext = _grain_extent(scene) if ext is None else ext
    cell = 2 * ext.max() * 1.02
    r_avail = cfg.container.diameter / 2 - ext.max() - 0.001
    k = int(np.floor(r_avail / cell))
    ij = np.array([(i, j) for i in range(-k - 1, k + 2) for j in range(-k - 1, k + 2)], float) * cell
    ij = ij[np.hypot(ij[:, 0], ij[:, 1]) <= max(r_avail, 0.0)]
    if len(ij) == 0:
        ij = np.zeros((1, 2))
    tilt_max = np.deg2rad(min(tilt_max_deg, 90.0))
    dz = 2 * ext.max() * np.sin(tilt_max) + 2 * max(gs.thickness for gs in scene.grain_specs) + 0.001
    n_layers = int(np.ceil(n / len(ij)))
    order = np.concatenate([rng.permutation(len(ij)) for _ in range(n_layers)])[:n]
    layer = np.arange(n) // len(ij)
    xy = ij[order] + rng.uniform(-1, 1, (n, 2)) * 0.02 * cell
    z = bottom + dz / 2 + layer * dz
    if tilt_max_deg >= 90:
        rot = Rotation.random(n, random_state=rng)
    else:
        yaw = rng.uniform(0, 2 * np.pi, n)
        tilt = rng.uniform(-tilt_max, tilt_max, (n, 2))
        flip = rng.choice([0, np.pi], n)
        rot = Rotation.from_euler("zyx", np.column_stack([yaw, tilt[:, 0], tilt[:, 1] + flip]))
    return np.column_stack([xy, z]), rot.as_quat(scalar_first=True)


def _grain_indices(scene: Scene) -> tuple[list, np.ndarray, np.ndarray]:
    """Per grain: its geoms (a list of index arrays), its free joint's (N_g, 7) qpos and (N_g, 6)
    dof indices (for holding grains in place and switching their contacts off and on)."""
    m = scene.model
    geoms = [np.flatnonzero(m.geom_bodyid == b) for b in scene.grain_body]
    return geoms, scene.grain_qadr[:, None] + np.arange(7), scene.grain_dadr[:, None] + np.arange(6)


def _grain_tops(scene: Scene, data, which=None) -> np.ndarray:
    """(N,) height of the highest surface point (m) of the grains ``which`` (indices; None: every
    grain, N = N_g)."""
    which = range(scene.n_grains) if which is None else np.asarray(which, int)
    tops = np.empty(len(which))
    for j, i in enumerate(which):
        b = scene.grain_body[i]
        tops[j] = (data.xpos[b, 2] + scene.grain_local_vertices[i] @ data.xmat[b, 6:9]).max() \
            + scene.grain_specs[i].thickness / 2
    return tops


def grain_polylines(scene: Scene, data: mujoco.MjData) -> list:
    """World-frame centre-line vertices of every grain, one (V_i, 3) array each (m)."""
    out = []
    for b, v in zip(scene.grain_body, scene.grain_local_vertices):
        out.append(data.xpos[b] + v @ data.xmat[b].reshape(3, 3).T)
    return out


# ----------------------------------------------------------------------------- stepping
def _run(scene: Scene, data, monitor: HealthMonitor, phase: str, duration: float, report: HealthReport,
         control=None, until=None, min_time: float = 0.0, observer=None, fine_while=None) -> float:
    """Step ``duration`` simulated seconds (or until ``until(data)`` after ``min_time``); returns the
    simulated time.  ``control(data, t)`` runs before every step; the health monitor, the observer,
    ``until`` and ``fine_while`` every ``_SAMPLE_EVERY`` steps.  While ``fine_while(data)`` holds, the
    step and the contacts' time constant are divided by ``SolverConfig.impact_substeps`` (stiffer
    contacts for impacts; see that field) and PGS runs ``SolverConfig.impact_iterations``.

    A divergence (NaN, or MuJoCo's own reset of the state after a bad qpos, qvel or QACC, seen at a
    health sample)
    stops the phase there (``PhaseHealth.stopped``), and every later ``_run`` of the same
    ``report`` only records the phase as skipped: the run's result is reported unhealthy at once
    instead of simulating a reset state for minutes."""
    if report.stopped:
        report.phases.append(monitor.skipped(phase))
        return 0.0
    m = scene.model
    dt0 = m.opt.timestep
    sub = scene.cfg.solver.impact_substeps if fine_while is not None else 1
    tc0 = m.geom_solref[:, 0].copy()
    it0 = m.opt.iterations
    it_fine = scene.cfg.solver.impact_iterations or it0
    ticks = int(round(duration / dt0)) * sub  # time in fine steps, exact integers
    monitor.begin(data, phase)
    k = tick = 0
    fine = False
    try:
        while tick < ticks:
            if sub > 1 and k % _SAMPLE_EVERY == 0:
                now = bool(fine_while(data))
                if now != fine:
                    fine = now
                    m.opt.timestep = dt0 / sub if fine else dt0
                    m.geom_solref[:, 0] = tc0 / sub if fine else tc0
                    m.opt.iterations = it_fine if fine else it0
            per = 1 if fine else sub
            if control is not None:
                control(data, tick * dt0 / sub)
                mujoco.mj_step(m, data)
                k += 1
                tick += per
                if k % _SAMPLE_EVERY:
                    continue
            else:
                step = max(min(_SAMPLE_EVERY, (ticks - tick) // per), 1)
                mujoco.mj_step(m, data, nstep=step)
                k += step
                tick += step * per
            monitor.sample(data, _SAMPLE_EVERY)
            if monitor.diverged(data):
                monitor.stop()
                break
            if observer is not None:
                observer(phase, scene, data)
            if until is not None and tick * dt0 / sub >= min_time and until(data):
                break
    finally:
        m.opt.timestep = dt0
        m.geom_solref[:, 0] = tc0
        m.opt.iterations = it0
    report.phases.append(monitor.end(data))
    return tick * dt0 / sub


def _target_link_pos(scene: Scene, data) -> np.ndarray:
    """(N_t, n_links, 3) link centres (centres of mass) in link order (m)."""
    return data.xipos[scene.target_bodies].copy() if scene.n_targets else np.zeros((0, 0, 3))


# ----------------------------------------------------------------------------- pile
def _curl_ramp(scene: Scene, data, duration: float):
    """A pour control that relaxes the strands from their placed arcs into their rest curl.

    The ball joints' spring reference (``model.qpos_spring``) starts at the placed joint
    rotations (no spring torque) and turns linearly (in rotation vector) to the rest
    shape (identity) over ``duration`` seconds, updated every 5 ms.  Released at once, the
    curl's stored energy threw strands out of the container at 6 m/s (measured).  The
    model's reference is the rest shape again when the ramp ends.
    """
    m = scene.model
    if scene.n_targets == 0 or duration <= 0:
        return None
    ball = np.delete(scene.target_bodies, target_root(scene.cfg), axis=1).ravel()  # every link but the root
    adr = m.jnt_qposadr[m.body_jntadr[ball]][:, None] + np.arange(4)
    rv0 = Rotation.from_quat(data.qpos[adr], scalar_first=True).as_rotvec()
    state = {"k": -1}

    def control(d, t):
        k = int(t / 0.005)
        if k == state["k"]:
            return
        state["k"] = k
        a = max(1.0 - t / duration, 0.0)
        m.qpos_spring[adr] = Rotation.from_rotvec(a * rv0).as_quat(scalar_first=True) if a > 0 else [1.0, 0.0, 0.0, 0.0]

    return control


def make_pile(cfg: WorldConfig, n_targets: int, target_type: str, seed: int) -> Pile:
    """Pour ``n_targets`` strands into the container, shake and let them settle.

    Uncached; use :class:`tangle_gym.world.cache.PileCache` (the world's
    ``World.pile``) to reuse piles.
    """
    if target_type not in TARGET_TYPES:
        raise ValueError(f"unknown target type {target_type!r}; known: {TARGET_TYPES}")
    if isinstance(n_targets, bool) or int(n_targets) != n_targets or not 1 <= n_targets <= 400:
        raise ValueError(f"n_targets must be an integer in [1, 400], got {n_targets!r}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    scene = build_scene(cfg, (), int(n_targets), target_type)
    data = mujoco.MjData(scene.model)
    data.qpos[: scene.n_target_qpos] = place_targets(scene, rng)
    mujoco.mj_forward(scene.model, data)
    mon = HealthMonitor(scene)
    rep = HealthReport()
    p = cfg.protocol
    m = scene.model
    lin = m.jnt_dofadr[m.body_jntadr[scene.target_bodies[:, target_root(cfg)]]][:, None] + np.arange(3)

    def falling(d):  # impact sub-steps while strands land (as for the grains' drop)
        return float(np.abs(d.qvel[lin]).max()) > cfg.solver.impact_speed

    sim = _run(scene, data, mon, "pour", p.pour_time, rep, control=_curl_ramp(scene, data, p.curl_time),
               fine_while=falling)
    A, f = p.shake_amplitude, p.shake_frequency
    sense = rng.choice([-1.0, 1.0])
    ci = scene.container_mocap

    def shake(d, t):
        # circular horizontal shaking that starts and (whole periods) ends at rest position
        w = 2 * np.pi * f * t
        d.mocap_pos[ci, 0] = A * np.sin(w)
        d.mocap_pos[ci, 1] = sense * A * (1.0 - np.cos(w))

    n_periods = max(int(round(p.shake_time * f)), 1) if p.shake_time > 0 else 0
    sim += _run(scene, data, mon, "shake", n_periods / f, rep, control=shake)
    data.mocap_pos[ci] = 0.0  # already there to within one step of motion
    sim += _run(scene, data, mon, "settle", p.settle_time, rep)
    # after mj_step, xpos belongs to the state before the last integration: recompute it for the stored qpos
    mujoco.mj_kinematics(scene.model, data)
    z = data.xipos[scene.target_bodies][..., 2]
    return Pile(int(n_targets), target_type, int(seed), data.qpos[: scene.n_target_qpos].copy(), float(z.max()),
                float(z.mean()), rep, sim, time.perf_counter() - t0, cfg.pile_key(n_targets, target_type, seed))


# ----------------------------------------------------------------------------- held still
class _HeldStill:
    """Bodies taken out of play: their geoms and bodies collide with nothing (contype and
    conaffinity 0, the bodies' too, so the broad phase drops their pairs), and :meth:`hold` keeps
    their joints where the last snapshot found them, at rest.  The drop's and the pour's
    waiting grains (:class:`_WaitingGrains`) and the lift's left-behind pile
    (:class:`_LeftBehind`) are held with it.  :meth:`restore` gives the (cached, reused) model its
    contacts back."""

    def __init__(self, m):
        self.m = m
        self.contype, self.conaffinity = m.geom_contype.copy(), m.geom_conaffinity.copy()
        self.body_contype, self.body_conaffinity = m.body_contype.copy(), m.body_conaffinity.copy()
        self.qidx = self.vidx = np.zeros(0, int)
        self.q = np.zeros(0)

    def _collide(self, bodies, on: bool):
        """Switch the contacts of ``bodies`` (indices; all of each body's geoms) off or back on."""
        m = self.m
        bodies = np.asarray(bodies, int)
        g = np.flatnonzero(np.isin(m.geom_bodyid, bodies))
        m.geom_contype[g] = self.contype[g] if on else 0
        m.geom_conaffinity[g] = self.conaffinity[g] if on else 0
        m.body_contype[bodies] = self.body_contype[bodies] if on else 0
        m.body_conaffinity[bodies] = self.body_conaffinity[bodies] if on else 0

    def _snapshot(self, d, qidx, vidx):
        """Hold the qpos entries ``qidx`` where they are now, and the dofs ``vidx`` at rest."""
        self.qidx, self.vidx = qidx, vidx
        self.q = d.qpos[qidx].copy()

    def hold(self, d, t: float = 0.0):
        """Put the held bodies back, at rest (call before every step; also ``control(d, t)``)."""
        if self.qidx.size:
            d.qpos[self.qidx] = self.q
            d.qvel[self.vidx] = 0.0

    def restore(self):
        """Give the (cached, reused) model its contacts back."""
        m = self.m
        m.geom_contype[:] = self.contype
        m.geom_conaffinity[:] = self.conaffinity
        m.body_contype[:] = self.body_contype
        m.body_conaffinity[:] = self.body_conaffinity


class _LeftBehind(_HeldStill):
    """Takes out of the simulation, during the lift and the hold, what the lifted cluster has left
    behind for good (``ProtocolConfig.freeze_left_behind``).

    The cluster is every body in a constraint island (``data.tree_island``) with a grain within
    ``MagnetConfig.range`` below the disk face.  The rest of the pile is frozen, all at once, as
    soon as all of it is more than ``margin`` below the cluster's lowest body centre and below
    anything else by as much, with a body of every frozen tree below the rim; ``margin`` is
    twice the largest body's reach plus 5 mm (no contact with the cluster is possible then).
    Its bodies stop colliding and are held where they are (:class:`_HeldStill`: qpos and qvel
    reset every step).  The count cannot change unless a cluster body later
    slides down by more than ``margin`` (a frozen tree keeps a body below the rim, hence is not
    picked; a body that falls off the cluster passes through them and stays unpicked either
    way).  What does change: the pile left behind stops settling.  The
    contacts of the left-behind pile were most of a hold step's cost.

    Why not MuJoCo's sleeping (``mjENBL_SLEEP``, MuJoCo 4.0.1): an island sleeps only when every
    tree in it is still, contacts with static or mocap bodies (the disk) never wake a tree
    (``engine_sleep.c``), and the Python bindings cannot put chosen trees to sleep.
    """

    def __init__(self, scene: Scene, ext: np.ndarray):
        m = scene.model
        super().__init__(m)
        self.scene = scene
        cfg = scene.cfg
        reach = max(cfg.targets.link_length / 2 + cfg.targets.spike_length + cfg.targets.thickness,
                    float(ext.max()) if ext.size else 0.0)
        self.margin = 2 * reach + 0.005
        self.rim = cfg.container.height
        self.trees = np.arange(m.ntree)
        self.dyn_bodies = np.flatnonzero(m.body_treeid >= 0)
        self.grain_trees = m.body_treeid[scene.grain_body]
        self.frozen = np.zeros(m.ntree, bool)

    def update(self, d, face_z: float):
        """Freeze what is left behind now (call every few steps, after a step)."""
        m = self.m
        isl = d.tree_island
        near = d.xipos[self.scene.grain_body, 2] > face_z - self.scene.cfg.magnet.range
        cluster = np.unique(isl[self.grain_trees[near]])
        cluster = cluster[cluster >= 0]
        z = d.xipos[self.dyn_bodies, 2]
        tree = m.body_treeid[self.dyn_bodies]
        in_cluster = np.isin(isl, cluster) | np.isin(self.trees, self.grain_trees[near])
        if not in_cluster.any():
            return
        z_low = z[in_cluster[tree]].min()
        zmax = np.full(m.ntree, -np.inf)
        zmin = np.full(m.ntree, np.inf)
        np.maximum.at(zmax, tree, z)
        np.minimum.at(zmin, tree, z)
        rest = ~self.frozen & ~in_cluster
        # a tree with a body below the rim cannot be picked while frozen; one leaning on the wall may
        # stick out above the rim (it held a whole pile unfrozen through the hold: measured)
        behind = rest & (zmax < z_low - self.margin) & (zmin < self.rim)
        others = rest & ~behind  # e.g. a body of the cluster out of contact for a step
        # the whole pile at once, and only with nothing else near it: a body still moving in the
        # pile would pass through a frozen neighbour (freezing island by island changed picks)
        if behind.any() and (not others.any() or zmin[others].min() > zmax[behind].max() + self.margin):
            self._freeze(d, np.flatnonzero(behind))

    def _freeze(self, d, trees):
        m = self.m
        self.frozen[trees] = True
        self._collide(np.flatnonzero(np.isin(m.body_treeid, trees)), on=False)
        dofs = np.concatenate([m.tree_dofadr[t] + np.arange(m.tree_dofnum[t]) for t in trees])
        joints = np.unique(m.dof_jntid[dofs])
        qpos = np.concatenate([m.jnt_qposadr[j] + np.arange({0: 7, 1: 4, 2: 1, 3: 1}[int(m.jnt_type[j])])
                               for j in joints])
        d.qvel[dofs] = 0.0
        self._snapshot(d, np.concatenate([self.qidx, qpos]), np.concatenate([self.vidx, dofs]))


class _WaitingGrains(_HeldStill):
    """Grains kept out of play until released (:class:`_HeldStill`): :meth:`hold` keeps them
    still where they were when :meth:`snapshot` last ran.  The layered drop and the batched pour
    hold their unreleased grains with it; after a release (:meth:`release`, then placing the
    released grains) call :meth:`snapshot` again, and :meth:`restore` at the end."""

    def __init__(self, scene: Scene, waiting):
        super().__init__(scene.model)
        self.bodies = np.asarray(scene.grain_body, int)
        _, self.hq, self.hv = _grain_indices(scene)
        self.waiting = np.zeros(scene.n_grains, bool)
        self.waiting[np.asarray(list(waiting), int)] = True
        self._collide(self.bodies[self.waiting], on=False)

    def release(self, grains):
        """Give the grains (indices) their contacts back; they are no longer held."""
        grains = np.asarray(list(grains), int)
        self.waiting[grains] = False
        self._collide(self.bodies[grains], on=True)

    def snapshot(self, d):
        """Hold the waiting grains where they are now."""
        w = np.flatnonzero(self.waiting)
        self._snapshot(d, self.hq[w].ravel(), self.hv[w].ravel())


class _LayeredDrop:
    """The drop's grain column released a layer at a time (``ProtocolConfig.drop_in_layers``).

    Layer 0 falls as placed; layer k is released ``k * dt`` later, moved down (or up) so that it
    lies as far above the highest grain top released so far as layer 0 lay above the pile's
    surface, with layer 0's downward speed: every layer falls about the drop height, onto what
    has landed before it.  ``dt`` is the time a released layer takes to fall one layer spacing, so
    the layers stream down at the rate the column would have.  Layers not yet released wait where
    they were placed (:class:`_WaitingGrains`).  Call as ``control(d, t)`` before every step;
    :meth:`restore` gives the (cached, reused) model its contacts back.

    With the free fall solved analytically (``analytic_free_fall``) layer 0 starts 2 mm above the
    pile at the speed of its fall, so the grains released before a layer are at most a layer or
    two above what has landed.  With the fall simulated (``landed_only``; the naive build) layer 0
    starts ``drop_height`` above the pile at rest, so the layers still falling are up to
    ``drop_height`` up; a layer is then placed above the released grains that have touched
    something (a contact since their release), or each layer would start ``drop_height`` above
    the one falling before it and the column would climb (found in session 10: 50 type-4 grains
    fell up to 0.5 m and tunnelled through the strands)."""

    def __init__(self, scene: Scene, pos: np.ndarray, v0: float, surface: float, landed_only: bool = False):
        m = scene.model
        self.scene, self.m, self.v0, self.surface = scene, m, float(v0), float(surface)
        self.landed = np.zeros(scene.n_grains, bool) if landed_only else None
        self.z = pos[:, 2].copy()
        z = np.round(self.z, 9)
        self.levels = np.unique(z)
        self.layers = [np.flatnonzero(z == lv) for lv in self.levels]
        g = scene.cfg.solver.gravity
        self.spacing = float(np.diff(self.levels).min()) if len(self.levels) > 1 else 0.0
        self.dt = (np.sqrt(self.v0 ** 2 + 2 * g * self.spacing) - self.v0) / g
        self.t_last = self.dt * (len(self.layers) - 1)
        if landed_only:  # geom -> grain (-1: not a grain), for reading who touched what
            self.geom_grain = np.full(m.ngeom, -1)
            for i, gg in enumerate(_grain_indices(scene)[0]):
                self.geom_grain[gg] = i
        self.next = 1
        self.waiting = None

    def __call__(self, d, t: float):
        if self.waiting is None:  # the first step: the layers above the first stop colliding and wait
            self.waiting = _WaitingGrains(self.scene, np.concatenate(self.layers[1:]) if len(self.layers) > 1 else [])
            self.waiting.snapshot(d)
        if self.landed is not None and d.ncon:  # the last step's contacts (the waiting grains have none)
            c = d.contact
            for gg in (c.geom1[:d.ncon], c.geom2[:d.ncon]):
                i = self.geom_grain[gg]
                self.landed[i[i >= 0]] = True
        released = False
        while self.next < len(self.layers) and t >= self.next * self.dt - 1e-12:
            self._release(d, self.next)
            self.next += 1
            released = True
        if released:
            self.waiting.snapshot(d)
        self.waiting.hold(d)

    def _release(self, d, k: int):
        mujoco.mj_kinematics(self.m, d)  # the released grains' current poses (a function of qpos only)
        before = np.concatenate(self.layers[:k])
        if self.landed is not None:
            before = before[self.landed[before]]
        tops = _grain_tops(self.scene, d, before)
        top = max(self.surface, float(tops.max())) if tops.size else self.surface
        shift = top - self.surface - (self.levels[k] - self.levels[0])
        w = self.waiting
        for i in self.layers[k]:
            d.qpos[w.hq[i, 2]] = self.z[i] + shift
            d.qvel[w.hv[i]] = 0.0
            d.qvel[w.hv[i, 2]] = -self.v0
        w.release(self.layers[k])

    def restore(self):
        if self.waiting is not None:
            self.waiting.restore()


# ----------------------------------------------------------------------------- pick
def picked_targets(link_pos: np.ndarray, rim_height: float, clearance: float = _PICK_CLEARANCE) -> np.ndarray:
    """The pick rule: a target is picked when *every* one of its link centres (centres of
    mass, ``data.xipos``) is more than ``clearance`` above the container rim at the end of
    the hold (lifted clear of the pile and of the container).

    Args:
        link_pos: (N_t, n_links, 3) link centres (m), e.g. ``data.xipos`` of the target bodies.
        rim_height: container rim height (m).

    Returns:
        (N_t,) bool.
    """
    link_pos = np.asarray(link_pos, dtype=float)
    if link_pos.ndim != 3 or link_pos.shape[2] != 3:
        raise ValueError(f"link_pos must have shape (N_t, n_links, 3), got {link_pos.shape}")
    return link_pos[..., 2].min(axis=1) > rim_height + clearance


def on_pile(scene: Scene, data, candidates: np.ndarray) -> np.ndarray:
    """Which of the ``candidates`` (the pick rule's targets, all links above the rim) still touch
    the pile: the targets joined to the floor or the container by a chain of contacts between
    targets (the pile is what rests on them).  On a pile that heaps above the rim these are
    strands lying on it, never lifted (they pass the rim rule before any pick), and lifted
    strands that still hang into it at the end of the hold (a partial nest whose bottom rests
    on the heap).  A lifted strand that hangs below the rim but touches nothing of the pile does
    not ground the strands it touches.  Contacts through grains do not count (a strand held by
    grains that lie on the pile is not found).

    Args:
        scene, data: the pick's scene and its final state (contacts are computed here).
        candidates: (N_t,) bool.

    Returns:
        (N_t,) bool, a subset of ``candidates``.
    """
    candidates = np.asarray(candidates, bool)
    if not candidates.any():  # nothing to judge: no contacts needed
        return candidates.copy()
    m = scene.model
    mujoco.mj_fwdPosition(m, data)  # the contacts of the final state
    strand = np.full(m.nbody, -1)
    strand[scene.target_bodies] = np.arange(scene.n_targets)[:, None]
    static = np.zeros(m.nbody, bool)
    static[0] = True  # the floor
    static[np.flatnonzero(m.body_mocapid == scene.container_mocap)] = True
    g1, g2 = data.contact.geom1[: data.ncon], data.contact.geom2[: data.ncon]
    b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
    s1, s2 = strand[b1], strand[b2]
    grounded = np.zeros(scene.n_targets, bool)
    grounded[s1[(s1 >= 0) & static[b2]]] = True
    grounded[s2[(s2 >= 0) & static[b1]]] = True
    pairs = (s1 >= 0) & (s2 >= 0) & (s1 != s2)
    a, b = s1[pairs], s2[pairs]
    while True:  # spread the ground along the strand-strand contacts until nothing changes
        new = np.union1d(b[grounded[a] & ~grounded[b]], a[grounded[b] & ~grounded[a]])
        if new.size == 0:
            break
        grounded[new] = True
    return candidates & grounded


def pick_scene(cfg: WorldConfig, pile: Pile, params: PickParams) -> Scene:
    """The (uncached) scene of a pick: the pile's targets, the grains and the magnet."""
    return build_scene(cfg, [params.grain] * params.grain_count, pile.n_targets, pile.target_type, magnet=True)


def magnet_force(scene: Scene, data, strength: float, face_z: float, axis_xy) -> np.ndarray:
    """(N_g,) upward magnet force on each grain (N), see :class:`MagnetConfig`."""
    mc = scene.cfg.magnet
    pos = data.xipos[scene.grain_body]
    d = face_z - pos[:, 2]
    r = np.hypot(pos[:, 0] - axis_xy[0], pos[:, 1] - axis_xy[1])
    s = np.exp(-np.maximum(r - mc.radius, 0.0) / mc.range)
    w = scene.model.body_mass[scene.grain_body] * scene.cfg.solver.gravity
    f = strength * w * np.exp(-d / mc.range) * s
    # a grain above the disk face (beside or on top of the magnet) is not pulled up
    above = pos[:, 2] > face_z
    return np.where(scene.ferromagnetic & ~above, f, 0.0)


def pick(cfg: WorldConfig, pile: Pile, params: PickParams, seed: int, scene: Scene | None = None,
         observer=None) -> PickResult:
    """Simulate one pick on a settled pile: drop, approach, energise, lift, hold, count.

    Args:
        cfg: world constants (must be the pile's).
        pile: a settled :class:`Pile`.
        params: the picker's choices.
        seed: seeds the grains' random positions and orientations.
        scene: a pre-built scene for (pile, params), e.g. from a cache.
        observer: optional ``observer(phase, scene, data)`` called every few
            steps (rendering, video); it must not modify ``data``.
    """
    t_wall = time.perf_counter()
    if pile.key and pile.key != cfg.pile_key(pile.n_targets, pile.target_type, pile.seed):
        raise ValueError("the pile was made with another configuration than cfg")
    rng = np.random.default_rng(seed)
    scene = scene if scene is not None else pick_scene(cfg, pile, params)
    m = scene.model
    data = mujoco.MjData(scene.model)
    data.qpos[: scene.n_target_qpos] = pile.qpos
    mon = HealthMonitor(scene)
    rep = HealthReport()
    g = cfg.solver.gravity
    mc = cfg.magnet
    strength = mc.strength if params.magnet_strength is None else params.magnet_strength
    times = {}

    # --- drop: analytic free fall, then simulated impact and settling
    p = cfg.protocol
    gap = p.drop_gap
    ext = _grain_extent(scene)
    surface = pile.top + cfg.targets.thickness / 2
    if p.analytic_free_fall:
        pos, quat = _place_grains(scene, rng, surface + gap, ext)
        fall = max(params.drop_height - gap, 0.0)
        v0 = np.sqrt(2 * g * fall)
        times["free_fall"] = float(v0 / g)
    else:  # release at the drop height and simulate the fall
        pos, quat = _place_grains(scene, rng, surface + max(params.drop_height, gap), ext)
        fall = v0 = 0.0
        times["free_fall"] = 0.0
    for i in range(scene.n_grains):
        a = scene.grain_qadr[i]
        data.qpos[a:a + 3] = pos[i]
        data.qpos[a + 3:a + 7] = quat[i]
        data.qvel[scene.grain_dadr[i] + 2] = -v0
    data.mocap_pos[scene.magnet_mocap] = [0, 0, pos[:, 2].max() + 0.1]
    mujoco.mj_forward(m, data)
    gd = scene.grain_dadr[:, None] + np.arange(3)

    def grains_still(d):
        return float(np.abs(d.qvel[gd]).max()) < p.drop_still_speed

    layered = _LayeredDrop(scene, pos, v0, surface, landed_only=not p.analytic_free_fall) if p.drop_in_layers else None
    column = pos[:, 2].max() - pos[:, 2].min() if layered is None else layered.spacing
    t_col = column / max(v0, 0.3) + np.sqrt(2 * column / g)
    t_min = p.drop_settle_time
    if layered is not None:  # the last layer is released t_last after the first
        t_col += layered.t_last
        t_min += layered.t_last
    if not p.analytic_free_fall:
        t_fall = float(np.sqrt(2 * max(params.drop_height, gap) / g))
        t_col += t_fall
        t_min += t_fall
    def impacting(d):
        return float(np.abs(d.qvel[gd]).max()) > cfg.solver.impact_speed

    # every pick sets the iterations of its phases itself (the scene is cached and reused)
    m.opt.iterations = cfg.solver.settle_iterations or cfg.solver.iterations

    try:
        times["drop"] = _run(scene, data, mon, "drop", p.drop_settle_time + t_col + 0.5, rep, control=layered,
                             until=grains_still, min_time=t_min, observer=observer, fine_while=impacting)
    finally:
        if layered is not None:
            layered.restore()

    # --- approach: descend until the face is press_depth below the top of the grains under the disk
    mi = scene.magnet_mocap
    floor_stop = cfg.targets.thickness

    def stop_height(d):
        tops = _grain_tops(scene, d)
        gp = d.xpos[scene.grain_body]
        under = np.hypot(gp[:, 0], gp[:, 1]) < mc.radius + ext
        under &= tops < cfg.container.height + 0.05
        if not under.any():
            return floor_stop
        return max(float(tops[under].max()) - mc.press_depth, floor_stop)

    # the poses of the drop's last qpos (after mj_step, xpos lags one integration; until pick
    # physics 0.3.0 the stop height was read from them, < 0.03 mm off)
    mujoco.mj_kinematics(m, data)
    z_stop = stop_height(data)
    # start above everything under the disk (a strand sticking up above the grains included)
    links = data.xipos[scene.target_bodies].reshape(-1, 3) if scene.n_targets else np.zeros((0, 3))
    reach = mc.radius + cfg.targets.link_length / 2
    under = links[np.hypot(links[:, 0], links[:, 1]) < reach, 2]
    tops = _grain_tops(scene, data)
    highest = z_stop
    if under.size:
        highest = max(highest, float(under.max()) + cfg.targets.link_length / 2)
    if tops.size:
        highest = max(highest, float(tops.max()))
    z_start = highest + mc.start_clearance
    data.mocap_pos[mi] = [0, 0, z_start]
    state = {"on": False, "hold": None}
    t_to_contact = (z_start - z_stop) / mc.approach_speed
    # energise during the approach when the delay is negative
    t_energise = t_to_contact + params.energise_delay
    xy = (0.0, 0.0)

    def apply_magnet(d, face):
        if state["on"]:
            d.xfrc_applied[scene.grain_body, 2] = magnet_force(scene, d, strength, face, xy)
        else:
            d.xfrc_applied[scene.grain_body, 2] = 0.0

    mg = scene.magnet_geom

    def pressed(d) -> float:
        """Deepest penetration (m) of any body into the disk (last step's contacts)."""
        n = d.ncon
        if not n:
            return 0.0
        c = d.contact
        sel = (c.geom1[:n] == mg) | (c.geom2[:n] == mg)
        return float(-c.dist[:n][sel].min()) if sel.any() else 0.0

    def approach(d, t):
        z = max(z_start - mc.approach_speed * t, z_stop)
        # full contact: the press depth below the top grain, or earlier where something under the disk
        # is pressed into it deeper than stop_penetration (a mocap disk is infinitely strong: it
        # pushed a trapped strand 8.5 mm into itself before this stop; a force limit could not
        # catch it, a light strand's soft contact pushing back with almost nothing)
        if state["hold"] is None and pressed(d) > mc.stop_penetration:
            state["hold"] = float(d.mocap_pos[mi, 2])
        if state["hold"] is not None:
            z = max(z, state["hold"])
        d.mocap_pos[mi, 2] = z
        if not state["on"] and t >= t_energise:
            state["on"] = True
        apply_magnet(d, z)

    t_rest = max(t_to_contact, t_energise) + params.dwell
    times["approach"] = _run(scene, data, mon, "approach", min(t_rest, t_to_contact + p.max_approach_time), rep,
                             control=approach, observer=observer)
    # --- lift
    m.opt.iterations = cfg.solver.iterations
    # the lift ends lift_height above the rim, or above the settled pile's top where it heaps
    # higher (MagnetConfig.lift_from): a nest lifted to the rim's height hung into such a heap
    base = cfg.container.height if mc.lift_from == "rim" else max(cfg.container.height, pile.top)
    z_top = base + mc.lift_height
    z0 = float(data.mocap_pos[mi, 2])
    if not state["on"]:  # a dwell shorter than the delay: energise now
        state["on"] = True

    freezer = _LeftBehind(scene, ext) if p.freeze_left_behind else None
    watch = None
    if freezer is not None:
        def watch(phase, sc, d):
            freezer.update(d, float(d.mocap_pos[mi, 2]))
            if observer is not None:
                observer(phase, sc, d)

    def lift(d, t):
        z = min(z0 + mc.lift_speed * t, z_top)
        d.mocap_pos[mi, 2] = z
        apply_magnet(d, z)
        if freezer is not None:
            freezer.hold(d)

    def hold(d, t):
        apply_magnet(d, z_top)
        if freezer is not None:
            freezer.hold(d)

    try:
        times["lift"] = _run(scene, data, mon, "lift", (z_top - z0) / mc.lift_speed, rep, control=lift,
                             observer=watch or observer)
        times["hold"] = _run(scene, data, mon, "hold", p.hold_time, rep, control=hold, observer=watch or observer)
    finally:
        if freezer is not None:
            freezer.restore()

    # --- count (positions of the final qpos: after mj_step, xpos lags one integration)
    mujoco.mj_kinematics(m, data)
    rim = cfg.container.height
    links = _target_link_pos(scene, data)
    picked = picked_targets(links, rim)
    lying = on_pile(scene, data, picked)
    if p.pick_rule == "clear":
        picked = picked & ~lying
    gpos = data.xpos[scene.grain_body].copy()
    lifted = int(((gpos[:, 2] > rim + _PICK_CLEARANCE) & scene.ferromagnetic).sum())
    n_picked = int(picked.sum())
    return PickResult(
        picked=picked, n_picked=n_picked, picking_ratio=n_picked / max(pile.n_targets, 1),
        grains_lifted=lifted, grains_lost=scene.n_grains - lifted, health=rep,
        sim_time=float(sum(times.values())), wall_time=time.perf_counter() - t_wall, phase_times=times,
        target_link_pos=links, grain_pos=gpos, rim_height=rim, contact_time=t_to_contact,
        target_qpos=data.qpos[: scene.n_target_qpos].copy(),
        final_qpos=data.qpos.copy(), final_mocap=data.mocap_pos.copy(),
        on_pile=lying, n_on_pile=int(lying.sum()),
        left_behind=(freezer.frozen[m.body_treeid[scene.target_bodies[:, 0]]].copy() if freezer is not None
                     else np.zeros(pile.n_targets, bool)),
    )


def remaining_pile(cfg: WorldConfig, pile: Pile, result: PickResult) -> Pile | None:
    """The pile left in the bin after ``result``: unpicked targets as they fell
    (velocities dropped), picked ones removed.  Grains are not left behind (the
    magnet's grains are redeployed at the next pick).  None when the bin is empty.
    """
    keep = ~np.asarray(result.picked, bool)
    if not keep.any():
        return None
    per = 7 + 4 * (cfg.targets.n_links - 1)
    q = result.target_qpos.reshape(pile.n_targets, per)[keep].ravel()
    links = result.target_link_pos[keep]
    return Pile(int(keep.sum()), pile.target_type, pile.seed, q, float(links[..., 2].max()),
                float(links[..., 2].mean()), HealthReport(), 0.0, 0.0, key="")

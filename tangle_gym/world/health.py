"""Numerical health report of a simulated phase.

Watches, for each phase: MuJoCo warnings (``data.warning``), NaN/inf in the
state, kinetic blow-up (a body faster than ``HealthConfig.max_speed``),
bodies outside the world box or below the floor, grains and strands whose centre
line passes through the container wall, and the deepest contact penetration, both
in metres and relative to the two geoms' combined half-thicknesses
(``penetration_ratio``: at 1 the centre lines or mid-planes of the two bodies
meet, the point where one body can pass through the other, i.e. tunnel).
Reports are returned with every result, never discarded.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

__all__ = ["PhaseHealth", "HealthReport", "HealthMonitor", "segment_box_distance"]

_WARNING_NAMES = [w.name for w in sorted(mujoco.mjtWarning.__members__.values(), key=int) if w.name != "mjNWARNING"]
#: how many escaped bodies a phase's report names
_NAMED_ESCAPES = 3
#: the warnings on which MuJoCo resets the state by itself (and only logs)
_RESETS = [int(getattr(mujoco.mjtWarning, f"mjWARN_BAD{x}")) for x in ("QPOS", "QVEL", "QACC")]


def segment_box_distance(a: np.ndarray, b: np.ndarray, half: np.ndarray, iterations: int = 30) -> np.ndarray:
    """(N,) signed distance (m, negative inside) of the segments ``a``-``b`` ((N, 3) each, in
    their boxes' frames) to boxes of half-sizes ``half`` ((N, 3)) centred at the origin.

    It is the minimum of the box's signed distance field along the segment; that field is
    convex (the box is), so a golden-section search finds it: 30 iterations narrow it to
    5e-7 of the segment's length (5 nm of a 10 mm link)."""
    d = b - a

    def sdf(t):
        q = np.abs(a + t[:, None] * d) - half
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    g = (np.sqrt(5.0) - 1.0) / 2.0
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    for _ in range(iterations):
        t1, t2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = sdf(t1) <= sdf(t2)  # the minimum lies in [lo, t2]
        hi, lo = np.where(left, t2, hi), np.where(left, lo, t1)
    return np.minimum(sdf((lo + hi) / 2), np.minimum(sdf(lo * 0), sdf(hi * 0 + 1)))


@dataclass
class PhaseHealth:
    """Health of one phase.  ``ok`` is False when anything went wrong."""

    phase: str
    steps: int = 0
    warnings: dict = field(default_factory=dict)
    nan: bool = False
    max_speed: float = 0.0
    speed_blowup: bool = False
    escaped: int = 0
    #: the first few bodies outside the world box at the end of the phase, by name with their
    #: position (m) and speed (m/s): ``g28 at (-0.501, -0.035, -0.003) moving 0.000 m/s``; empty when
    #: none escaped (rows before session 45 name the position only)
    escaped_bodies: str = ""
    below_floor: int = 0
    grains_in_wall: int = 0
    #: strands with a point of a stem's centre line past the container wall's mid-plane (below
    #: the rim, deeper than the stem's radius from the outer face): the wall pushes such a point
    #: out of the far side, so the strand threads through it (tunnelled).  A stem pressed less
    #: deep is a soft contact (the penetration ratio judges it) and springs back; spikes are
    #: judged by the ratio alone
    targets_in_wall: int = 0
    max_penetration: float = 0.0
    max_penetration_ratio: float = 0.0
    #: the two geoms of the contact that set ``max_penetration_ratio``, named by body and part:
    #: ``t<strand>_<link> stem`` / ``spike``, ``g<grain>``, ``stave<k>``, ``container_floor``,
    #: ``floor``, ``magnet_disk`` (empty when no contact penetrated)
    deepest_pair: str = ""
    #: ``max_penetration_ratio`` with the depth of every capsule-box contact computed from the two
    #: geoms' poses (exact) instead of the contact's depth, which MuJoCo 4.0.1 caps at the
    #: capsule's radius + the box's half-size beyond the radius and 4.1.0 over-reports there (up
    #: to 1.8x, benchmarks/mujoco_version_probe.py); other pairs as reported.  The alarm reads it
    #: where ``HealthConfig.penetration_depth`` is "geometry" (NaN in a pile file cached before
    #: it was read, session 17)
    geometric_penetration_ratio: float = 0.0
    geometric_deepest_pair: str = ""
    #: which reading the alarm compared with ``HealthConfig.max_penetration_ratio``: "contact"
    #: (``max_penetration_ratio``) or "geometry" (``geometric_penetration_ratio``)
    penetration_reading: str = "contact"
    penetration_exceeded: bool = False
    #: the phase was cut short where MuJoCo reset the state after a divergence (its bad qpos,
    #: qvel or QACC warnings) or the state went NaN: what is left of the run is no longer its physics, and
    #: stepping on cost minutes a pick (a reset puts every body back at the model's initial pose; a CG pick at 4.1.0
    #: ran over 8 minutes where it takes 6 s)
    stopped: bool = False
    #: not simulated: an earlier phase of the same run was stopped
    skipped: bool = False

    @property
    def alarm_ratio(self) -> tuple:
        """(ratio, pair) of the reading the penetration alarm judged."""
        if self.penetration_reading == "geometry":
            return self.geometric_penetration_ratio, self.geometric_deepest_pair
        return self.max_penetration_ratio, self.deepest_pair

    @property
    def ok(self) -> bool:
        return not (self.warnings or self.nan or self.speed_blowup or self.escaped or self.below_floor
                    or self.grains_in_wall or self.targets_in_wall or self.penetration_exceeded
                    or self.stopped or self.skipped)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        return d


@dataclass
class HealthReport:
    """Per-phase health of one run (pile generation or pick)."""

    phases: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(p.ok for p in self.phases)

    @property
    def stopped(self) -> bool:
        """A phase was cut short by a divergence (the later phases are skipped)."""
        return any(p.stopped or p.skipped for p in self.phases)

    @property
    def problems(self) -> list:
        """Human-readable list of what went wrong, empty when healthy."""
        out = []
        for p in self.phases:
            if p.ok:
                continue
            bits = [f"{k} x{v}" for k, v in p.warnings.items()]
            bits += [n for n in ("nan", "speed_blowup") if getattr(p, n)]
            if p.stopped:
                bits.append(f"stopped after {p.steps} steps (diverged; the later phases are skipped)")
            if p.skipped:
                bits.append("skipped (an earlier phase diverged)")
            if p.penetration_exceeded:
                ratio, pair = p.alarm_ratio
                bits.append(f"penetration_exceeded ({ratio:.2f}: {pair or '?'}"
                            + (", geometric)" if p.penetration_reading == "geometry" else ")"))
            if p.escaped:
                bits.append(f"escaped={p.escaped}" + (f" ({p.escaped_bodies})" if p.escaped_bodies else ""))
            bits += [f"{n}={getattr(p, n)}" for n in ("below_floor", "grains_in_wall", "targets_in_wall") if getattr(p, n)]
            out.append(f"{p.phase}: " + ", ".join(bits))
        return out

    def to_dict(self) -> dict:
        return {"ok": self.ok, "problems": self.problems, "phases": [p.to_dict() for p in self.phases]}

    def extend(self, other: "HealthReport") -> "HealthReport":
        return HealthReport(self.phases + other.phases)


class HealthMonitor:
    """Samples a running simulation; one instance per scene."""

    def __init__(self, scene):
        self.scene = scene
        m = scene.model
        cfg = scene.cfg.health
        self.cfg = cfg
        jt = m.jnt_type
        free = np.flatnonzero(jt == mujoco.mjtJoint.mjJNT_FREE)
        self.free_dof = np.concatenate([m.jnt_dofadr[free][:, None] + np.arange(3)]).ravel() if len(free) else np.zeros(0, int)
        self.dyn_bodies = np.flatnonzero(m.body_dofnum > 0)
        self.floor_z = -scene.cfg.container.wall_thickness
        self.r_in = scene.cfg.container.diameter / 2
        self.wall_h = scene.cfg.container.height
        # half-thickness of every geom: how deep another body may go before it reaches this
        # one's centre line (capsule radius, smallest box half-size, cylinder min(radius, half-height))
        gt, gs = m.geom_type, m.geom_size
        half = np.full(m.ngeom, np.inf)
        G = mujoco.mjtGeom
        for t, h in ((G.mjGEOM_CAPSULE, gs[:, 0]), (G.mjGEOM_SPHERE, gs[:, 0]), (G.mjGEOM_BOX, gs.min(axis=1)),
                     (G.mjGEOM_CYLINDER, gs[:, :2].min(axis=1)), (G.mjGEOM_ELLIPSOID, gs.min(axis=1))):
            sel = gt == t
            half[sel] = h[sel]
        self.half_thickness = half
        # capsule-box pairs get their depth from the poses too (geometric_penetration_ratio)
        self._capsule = gt == G.mjGEOM_CAPSULE
        self._box = gt == G.mjGEOM_BOX
        self._size = gs
        self._target_geoms = set(np.asarray(scene.target_geoms).tolist())
        # points along every grain's centre line (body frame, at most a thickness apart) for the wall
        # check: a grain's centre of mass is no test, a hooked U or zigzag hanging over the rim has
        # its centre in the wall ring, below the rim, with every segment outside the wall (seen)
        pts, owner, radius = [], [], []
        for k, (v, gs) in enumerate(zip(scene.grain_local_vertices, scene.grain_specs)):
            for a, b in zip(v[:-1], v[1:]):
                n = int(np.ceil(np.linalg.norm(b - a) / gs.thickness)) + 1
                pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
                owner += [k] * n
                radius += [gs.thickness / 2] * n
        self._line_pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        self._line_grain = np.array(owner, int)
        self._line_radius = np.array(radius)
        # points along every strand link's stem (body frame: along x from 0 to the link length, at
        # most a thickness apart), for the same wall check on the strands
        tc = scene.cfg.targets
        n = int(np.ceil(tc.link_length / tc.thickness)) + 1
        self._stem_s = np.linspace(0.0, tc.link_length, n)
        self._phase = None
        self._warn0 = None
        self._deepest = None  # (geom1, geom2) of the phase's deepest contact so far
        self._geo_deepest = None  # the same by the geometric reading

    def geom_label(self, g: int) -> str:
        """Who geom ``g`` belongs to: ``t3_5 stem`` (strand 3, link 5), ``t3_5 spike``, ``g7``
        (grain 7), or the geom's own name (``stave4``, ``container_floor``, ``floor``, ...)."""
        m = self.scene.model
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name:
            return name
        body = self.body_label(int(m.geom_bodyid[g]))
        if g in self._target_geoms:  # a link's first geom is its stem, the others its spikes
            return f"{body} {'stem' if g == m.body_geomadr[m.geom_bodyid[g]] else 'spike'}"
        return body

    def body_label(self, b: int) -> str:
        """Body ``b``'s name (``t3_5``, ``g7``, ...), or ``body<b>`` for an unnamed one."""
        return mujoco.mj_id2name(self.scene.model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    def _escape_label(self, data, b: int, x) -> str:
        """``g145 at (-0.480, 0.544, -0.003) moving 0.000 m/s``: an escaped body's name, position (m)
        and speed (m/s, of its frame's origin) at the end of the phase.  The speed tells a body
        at rest outside the box (a grain that fell off the magnet and rolled or slid out on the
        floor plane, which is unbounded for collisions) from one still flying out."""
        v = np.zeros(6)
        mujoco.mj_objectVelocity(self.scene.model, data, mujoco.mjtObj.mjOBJ_BODY, b, v, 0)
        return f"{self.body_label(b)} at ({x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f}) moving {np.linalg.norm(v[3:]):.3f} m/s"

    def begin(self, data, phase: str):
        self._phase = PhaseHealth(phase, penetration_reading=self.cfg.penetration_depth)
        self._deepest = self._geo_deepest = None
        self._warn0 = np.array([data.warning[i].number for i in range(len(_WARNING_NAMES))])

    def sample(self, data, steps: int = 0):
        """Cheap check, called every few steps."""
        p = self._phase
        p.steps += steps
        if self.free_dof.size:
            v = data.qvel[self.free_dof].reshape(-1, 3)  # linear velocity of every free body
            vmax = float(np.sqrt((v * v).sum(axis=1).max()))
            if not np.isfinite(vmax):
                p.nan = True
            else:
                p.max_speed = max(p.max_speed, vmax)
        if data.ncon:
            c = data.contact
            d = c.dist[: data.ncon]
            pen = float(-d.min())
            if np.isfinite(pen):
                p.max_penetration = max(p.max_penetration, pen)
                g1, g2, r, rg, _ = self.contact_ratios(data)
                i = int(np.argmax(r))
                if r[i] > p.max_penetration_ratio:
                    p.max_penetration_ratio = float(r[i])
                    self._deepest = (int(g1[i]), int(g2[i]))
                i = int(np.argmax(rg))
                if rg[i] > p.geometric_penetration_ratio:
                    p.geometric_penetration_ratio = float(rg[i])
                    self._geo_deepest = (int(g1[i]), int(g2[i]))

    def contact_ratios(self, data) -> tuple:
        """(geom1, geom2, ratio, geometric, capsule_box), (ncon,) each, of ``data``'s contacts:
        the penetration as a fraction of the two geoms' half-thicknesses by MuJoCo's contact depth
        and by the geometric reading, and which contacts are capsule-box pairs (the ones the
        geometric reading reads from the poses)."""
        n = data.ncon
        c = data.contact
        g1, g2, dist = c.geom1[:n], c.geom2[:n], c.dist[:n]
        h = self.half_thickness
        ratio = -dist / (h[g1] + h[g2])
        geometric, capsule_box = self._geometric_ratio(data, g1, g2, ratio)
        return g1, g2, ratio, geometric, capsule_box

    def _geometric_ratio(self, data, g1, g2, ratio) -> tuple:
        """(ratios, capsule_box): the contacts' penetration ratios with every capsule-box contact's
        depth read from the two geoms' poses, and the mask of those contacts.  Every one, not only
        the deep ones: for a capsule through a box
        MuJoCo 4.0.1 can report a contact of almost no depth (a 1.5 mm bar through a 4 mm wall
        box read 0.005 for an exact 1.0; of 1,162 random bar poses 0.95 to 1.0 deep the reading was
        0.45 short on average, never over: an ad-hoc probe, session 17; the tests keep a bar
        through the wall at 45 degrees, read 0.44 for 1.0).  Pairs MuJoCo's collision did not
        report are not read (a bar through the wall radially made no contact at all)."""
        cap, box, size = self._capsule, self._box, self._size
        swap = box[g1] & cap[g2]
        c = np.where(swap, g2, g1)
        b = np.where(swap, g1, g2)
        capsule_box = cap[c] & box[b]
        sel = np.flatnonzero(capsule_box)
        if not sel.size:
            return ratio, capsule_box
        c, b = c[sel], b[sel]
        rb = data.geom_xmat[b].reshape(-1, 3, 3)
        axis = data.geom_xmat[c].reshape(-1, 3, 3)[:, :, 2] * size[c, 1:2]  # half the segment
        centre = np.einsum("nji,nj->ni", rb, data.geom_xpos[c] - data.geom_xpos[b])  # box frame
        axis = np.einsum("nji,nj->ni", rb, axis)
        depth = size[c, 0] - segment_box_distance(centre - axis, centre + axis, size[b])
        out = ratio.copy()
        out[sel] = depth / (self.half_thickness[c] + self.half_thickness[b])
        return out, capsule_box

    def diverged(self, data) -> bool:
        """The running phase went NaN or MuJoCo reset the state (bad qpos, qvel or QACC) since
        :meth:`begin`."""
        return self._phase.nan or any(data.warning[i].number > self._warn0[i] for i in _RESETS)

    def stop(self):
        """Mark the running phase as cut short (see ``PhaseHealth.stopped``)."""
        self._phase.stopped = True

    def skipped(self, phase: str) -> PhaseHealth:
        """The record of a phase not simulated because an earlier one was stopped."""
        return PhaseHealth(phase, penetration_reading=self.cfg.penetration_depth, skipped=True)

    def end(self, data) -> PhaseHealth:
        p = self._phase
        self.sample(data)
        warn = np.array([data.warning[i].number for i in range(len(_WARNING_NAMES))]) - self._warn0
        p.warnings = {_WARNING_NAMES[i]: int(w) for i, w in enumerate(warn) if w > 0}
        if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
            p.nan = True
        c = self.cfg
        p.speed_blowup = p.max_speed > c.max_speed
        p.penetration_exceeded = p.alarm_ratio[0] > c.max_penetration_ratio
        x = data.xpos[self.dyn_bodies]
        if np.all(np.isfinite(x)):
            outside = (np.abs(x[:, 0]) > c.world_half_width) | (np.abs(x[:, 1]) > c.world_half_width) | (x[:, 2] > c.world_height)
            p.escaped = int(outside.sum())
            p.escaped_bodies = ", ".join(self._escape_label(data, int(self.dyn_bodies[i]), x[i])
                                         for i in np.flatnonzero(outside)[:_NAMED_ESCAPES])
            if p.escaped > _NAMED_ESCAPES:
                p.escaped_bodies += f" and {p.escaped - _NAMED_ESCAPES} more"
            p.below_floor = int((x[:, 2] < self.floor_z - 0.002).sum())
        sc = self.scene
        if sc.n_grains and self._line_grain.size:
            # a grain with a point of its centre line inside the wall (deeper than its own radius from
            # the wall's faces, below the rim) went through the wall
            b = sc.grain_body[self._line_grain]
            x = data.xpos[b] + np.einsum("nij,nj->ni", data.xmat[b].reshape(-1, 3, 3), self._line_pts)
            cpos = data.mocap_pos[sc.container_mocap]
            r = np.hypot(x[:, 0] - cpos[0], x[:, 1] - cpos[1])
            h, t = self._line_radius, sc.wall_thickness
            inside = (r > self.r_in + h) & (r < self.r_in + t - h) & (x[:, 2] < self.wall_h - h)
            p.grains_in_wall = int(np.unique(self._line_grain[inside]).size)
        p.targets_in_wall = self.targets_in_wall(data)
        if self._deepest is not None:
            p.deepest_pair = " / ".join(self.geom_label(g) for g in self._deepest)
        if self._geo_deepest is not None:
            p.geometric_deepest_pair = " / ".join(self.geom_label(g) for g in self._geo_deepest)
        self._phase = None
        return p

    def targets_in_wall(self, data) -> int:
        """Strands with a point of a stem's centre line past the container wall's mid-plane (below
        the rim, deeper than the stem's radius from the outer face) in ``data``'s current poses."""
        sc = self.scene
        if not sc.n_targets:
            return 0
        b = sc.target_bodies.ravel()  # (N_t * n_links,) strand-major
        x = data.xpos[b][:, None, :] + self._stem_s[None, :, None] * data.xmat[b][:, None, [0, 3, 6]]
        cpos = data.mocap_pos[sc.container_mocap]
        r = np.hypot(x[..., 0] - cpos[0], x[..., 1] - cpos[1])
        h, t = sc.cfg.targets.thickness / 2, sc.wall_thickness
        inside = (r > self.r_in + t / 2) & (r < self.r_in + t - h) & (x[..., 2] < self.wall_h - h)
        return int(inside.reshape(sc.n_targets, -1).any(axis=1).sum())

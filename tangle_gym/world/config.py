"""Every physical constant of the picking world, and the named fidelity presets.

All values SI (metres, kilograms, seconds, newtons).  ``default_config(preset)``
returns a :class:`WorldConfig`; change a field with ``cfg.replace(...)`` or the
sub-configs' ``dataclasses.replace``.

Where a value comes from the paper it says so; the rest were chosen and
measured here (docs/performance.md holds the measurements).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = [
    "SolverConfig", "ContainerConfig", "TargetConfig", "MagnetConfig", "ProtocolConfig",
    "HealthConfig", "WorldConfig", "PRESETS", "default_config",
]


def _check_positive(obj, *names):
    for n in names:
        v = getattr(obj, n)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{type(obj).__name__}.{n} must be positive and finite, got {v!r}")


@dataclass(frozen=True)
class SolverConfig:
    """MuJoCo numerics.

    Facts measured on MuJoCo 4.0.1 for this millimetre-scale scene: Newton is
    about 1 s per step at 50+50 bodies, CG went NaN within 0.1 s; PGS with
    ``implicitfast`` is stable and the fastest.  The elliptic cone (3 rows per
    contact instead of 4, and the exact Coulomb cone) is about 30 % cheaper
    per step than the pyramidal one at 20 iterations (docs/performance.md).
    A 2 ms step went NaN in the lift.  Impact penetration is set by the contact
    time constant, not the step: a grain column landing at 2 m/s penetrates
    about 1.45 mm (solref 2 ms) at a step of 1 ms and still at 0.125 ms
    (measured), about 0.74 mm per m/s of impact speed.  MuJoCo's default contact softness
    (solref 0.02 s) lets millimetre bodies sink by about 6 mm, so contacts are
    much stiffer here.

    PGS iterations decide the picking ratio, not just the numerics: at 10 (and
    6) iterations the contact forces inside the curled pile are so far from
    converged that the strands hold together as one network and the magnet
    lifts whole nests; spiky 50/50, 20 episodes, against ``reference``
    (0.030): 10 iterations +0.203 +- 0.143, 20 +0.060 +- 0.099, 30 +0.012 +-
    0.033, 50 +0.015 +- 0.05 (docs/performance.md).  Hence 30 by default (the ``default``
    preset settles at 20, see ``settle_iterations``).  The
    pile's big island always uses all of them (``opt.tolerance`` 1e-5 stops
    only the small islands early: measured, not adopted).
    """

    timestep: float = 0.001
    solver: str = "PGS"
    iterations: int = 30
    cone: str = "elliptic"
    integrator: str = "implicitfast"
    solref: tuple = (0.002, 1.0)
    solimp: tuple = (0.95, 0.99, 0.0005, 0.5, 2.0)
    margin: float = 0.0
    gravity: float = 9.81
    #: put bodies to sleep once still (MuJoCo >= 3.3 islands); settled piles only
    sleep: bool = False
    #: collide only the pairs that matter (see :mod:`tangle_gym.world.scene`); False
    #: collides every geom with every other (the naive build)
    contact_filter: bool = True
    #: while any grain of the drop moves faster than ``impact_speed`` (m/s), the step and the
    #: contact time constant are divided by this: impact penetration is about
    #: speed x time constant / 2 (measured: a 2 m/s landing reached the two bodies' combined
    #: half-thicknesses with 2 ms, i.e. they could pass through each other)
    impact_substeps: int = 4
    impact_speed: float = 0.3
    #: PGS iterations during the drop and the approach (None: ``iterations``).  The bias of too
    #: few iterations shows in the lift (whole nests lifted, see above); ``default`` settles at
    #: 20 and lifts at 30 (spiky 50/50: +0.008 +- 0.028 against reference, 15 % less wall time
    #: than 30 throughout; at 15, +0.025 +- 0.054 with a 23-of-50 partial nest lift)
    settle_iterations: int | None = None
    #: PGS iterations during impact sub-steps (None: the phase's own iterations).  A probe, used
    #: by no preset: at ``default``, 10 saved nothing (the grains bounce longer, so more of the
    #: drop is sub-stepped) and 5 lifted a whole nest (docs/performance.md, session 7).
    impact_iterations: int | None = None
    #: MuJoCo's ``impratio``: the friction rows' impedance over the normal rows' (elliptic cone
    #: only); above 1, friction is "harder", i.e. a resting contact creeps less under a tangential
    #: load (soft constraints let it creep).  A probe of the granular discrepancies, used by no preset.
    impratio: float = 1.0
    #: MuJoCo's noslip post-solver iterations (0: off), which remove the residual slip of the
    #: soft friction rows.  A probe, used by no preset.
    noslip_iterations: int = 0

    def __post_init__(self):
        _check_positive(self, "timestep", "gravity")
        if self.timestep > 0.004:
            raise ValueError("timestep above 4 ms blows up this scene (measured); use <= 0.004 s")
        if self.solver not in ("PGS", "CG", "Newton"):
            raise ValueError(f"solver must be PGS, CG or Newton, got {self.solver!r}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone must be pyramidal or elliptic, got {self.cone!r}")
        if self.integrator not in ("Euler", "implicit", "implicitfast", "RK4"):
            raise ValueError(f"unknown integrator {self.integrator!r}")
        if not (isinstance(self.impact_substeps, int) and 1 <= self.impact_substeps <= 16):
            raise ValueError(f"impact_substeps must be an integer in [1, 16], got {self.impact_substeps!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be a positive integer, got {self.iterations!r}")
        if self.settle_iterations is not None and not (isinstance(self.settle_iterations, int)
                                                       and self.settle_iterations >= 1):
            raise ValueError(f"settle_iterations must be None or a positive integer, got {self.settle_iterations!r}")
        if self.impact_iterations is not None and not (isinstance(self.impact_iterations, int)
                                                       and self.impact_iterations >= 1):
            raise ValueError(f"impact_iterations must be None or a positive integer, got {self.impact_iterations!r}")
        if not (np.isfinite(self.impratio) and self.impratio >= 1e-4):
            raise ValueError(f"impratio must be a finite number >= 1e-4 (MuJoCo's bound), got {self.impratio!r}")
        if not (isinstance(self.noslip_iterations, int) and self.noslip_iterations >= 0):
            raise ValueError(f"noslip_iterations must be a non-negative integer, got {self.noslip_iterations!r}")


@dataclass(frozen=True)
class ContainerConfig:
    """Cylindrical container built from box staves (a mesh tube would collide as
    its convex hull, i.e. as a solid cylinder).  Paper 2.2.1: diameter 100 mm."""

    diameter: float = 0.100
    height: float = 0.060
    wall_thickness: float = 0.004
    #: m, the staves' thickness in scenes with targets (piles, picks; None: ``wall_thickness``).
    #: Thin stems pressed by the pile sink into the wall (soft contacts) and, past its mid-plane,
    #: are pushed out of the far side: the strand threads through it and stays (the health
    #: report's ``targets_in_wall``).  With 4 mm walls that left 11 of 18 spiky ``fast`` piles
    #: (N_t = 20, 30, 50) threaded, ``default`` 1 of 18, ``reference`` 0 of 4; with 8 mm at
    #: ``fast`` 0 of 18 (docs/performance.md, session 14).  The inside is unchanged; granular
    #: runs (no targets) keep ``wall_thickness``, and so do their keys
    strand_wall_thickness: float | None = None
    n_staves: int = 24
    friction: float = 0.5

    def __post_init__(self):
        _check_positive(self, "diameter", "height", "wall_thickness")
        if self.strand_wall_thickness is not None:
            _check_positive(self, "strand_wall_thickness")
        if self.n_staves < 8:
            raise ValueError("n_staves must be >= 8 to approximate a cylinder")

    def wall(self, with_targets: bool) -> float:
        """The staves' thickness (m) of a scene with or without targets."""
        return self.strand_wall_thickness if with_targets and self.strand_wall_thickness is not None else self.wall_thickness


@dataclass(frozen=True)
class TargetConfig:
    """Flexible, non-ferromagnetic targets: chains of capsules with ball joints.

    Paper 2.2: length 100 mm, thickness 1 mm; two types, non-spiky (woollen
    yarn) and spiky (parsley-like stems with short side spikes).  Bending: a
    joint between links of length l has rotational stiffness EI / l and
    damping stiffness * damping_time.
    """

    length: float = 0.100
    thickness: float = 0.001
    n_links: int = 10
    density: float = 1000.0          # kg/m^3 (stems and damp yarn; the paper gives none)
    #: EI of the non-spiky (yarn) and spiky (stem) strands, N m^2.  Not measured (the paper gives
    #: none): calibrated.  With 2e-7 the poured pile collapsed into a mat 2 to 9 mm thick that
    #: grains rested on, and type-4 grains picked 0 to 2 of 50 targets; at 2e-6 (gravity bending
    #: length (EI / (rho A g))^(1/3) = 64 mm, i.e. a 100 mm strand holds its curl) curled strands
    #: make a nest about 20 mm deep that grains sink into (docs/performance.md, "calibration").
    bending_stiffness: float = 2e-6
    spiky_bending_stiffness: float = 2e-6
    damping_time: float = 0.01       # s
    armature: float = 1e-8           # kg m^2 per joint DOF: keeps the explicit springs stable at 1 ms
    #: friction of strands on everything (MuJoCo takes the larger of two geoms' values).  Calibrated:
    #: 1.0 locked the curled strands of a pile into one network (0, 14 or all 50 picked); 0.5 is
    #: about yarn on steel
    friction: float = 0.5
    #: spiky targets: one pair of spikes per `spike_every` links (with `spike_spacing` None), each spike a capsule
    #: spike length (m); 6 mm spikes on 2e-6 stems made a nest that held the grains against the
    #: magnet (a third of the grains stayed behind, 0 to 2 targets picked): 4 mm
    spike_length: float = 0.004
    #: spike diameter (m); as thick as the stem: thinner spikes (0.6 mm was tried) came within
    #: 5 % of passing through grains when the magnet pressed the cluster
    spike_thickness: float = 0.001
    spike_every: int = 1
    #: m between a stem's spike pairs along it (None: one pair per ``spike_every`` links, the
    #: layout of every preset until session 30).  The pairs sit at ``(k + 1/2) * spike_spacing``
    #: from the base (the spacing rounded so that a whole number of pairs fits the length), each
    #: on the link that holds that point: the spiky target is then the same for every
    #: ``n_links``.  With None a 10-link stem (``default``) had half the spikes of ``reference``'s
    #: 20-link one and an 8-link stem (``fast``) 40 %, and fewer spikes lift whole spiky nests:
    #: 5 mm took ``default``'s 50/50 spiky bias from +0.071 +- 0.062 to -0.001 +- 0.014 and
    #: ``fast``'s 20/20 one from +0.35 to -0.01 (docs/performance.md, "Session 30").  At 20 links
    #: 5 mm is the one-pair-a-link model, and hashes as it (``reference`` kept its keys)
    spike_spacing: float | None = 0.005
    #: False: a contact between two spikes is frictionless (the spike geoms get condim 1; MuJoCo
    #: gives a pair the larger condim of its two geoms, so a spike keeps its friction against
    #: stems, grains, walls and the magnet).  A probe of session 33: spike-spike contacts are
    #: about 30 % of a spiky pile's, and condim 1 takes two of their three constraint rows
    #: (docs/performance.md, "Session 33").  True in every preset
    spike_spike_friction: bool = True
    #: which link carries a strand's free joint: "middle" halves the depth of the kinematic tree
    #: (the same mechanics; at 50 spiky strands J M^-1 J' 15 to 45 % cheaper, a lift or hold step
    #: about 20 % cheaper, drop and approach within noise, measured); "base" is the plain chain a
    #: naive build would make
    root: str = "middle"
    spike_angle_deg: float = 50.0    # angle between spike and stem axis
    #: rest shape: cut yarn and herb stems are not straight.  Each strand's unstressed shape is
    #: a helix of this radius (m) and pitch (m per turn), radius and pitch varied per strand by
    #: +-``curl_spread`` (fraction) and handedness random; both fixed by the strand's index, so a
    #: scene's physics does not depend on the pile seed.  0 gives straight strands.  Straight
    #: strands poured as arcs settle into a flat mat thinner than a grain (50 strands cover less
    #: than one layer of the 100 mm container), which grains cannot penetrate: picking ratios
    #: near 0.01 at every preset (docs/performance.md).  Curled strands make a loose nest.
    curl_radius: float = 0.010
    curl_pitch: float = 0.030
    #: spiky stems: a little wider curl, so that the spikes of one turn clear the next
    spiky_curl_radius: float = 0.012
    curl_spread: float = 0.25
    #: how a poured strand's placed arc starts (:func:`tangle_gym.world.protocol.place_targets`):
    #: "chord", every link a chord of the circle of radius R about the container's axis; "tangent"
    #: (until session 17), the first link along the circle's tangent, which puts the links on a
    #: circle offset by R sin(theta / 2) (theta the turn per link: 5 mm at 10 links, 6.2 mm at 8),
    #: so that the outer ring's strands started inside the wall (stems up to 1.7 mm, spikes 4.8
    #: mm past the inner face at ``fast``) and ``default`` settled a spike of about 2 strands in
    #: 50 at a wall stave's mid-plane (benchmarks/pile_health.py --audit).  Every preset pours
    #: "chord" since session 17; "tangent" reproduces the piles and rows recorded before
    arc_start: str = "chord"

    def __post_init__(self):
        _check_positive(self, "length", "thickness", "density", "bending_stiffness", "spiky_bending_stiffness",
                        "damping_time", "spike_length", "spike_thickness")
        if not (isinstance(self.n_links, int) and 2 <= self.n_links <= 100):
            raise ValueError(f"n_links must be an integer in [2, 100], got {self.n_links!r}")
        if self.spike_every < 1:
            raise ValueError("spike_every must be >= 1")
        if self.spike_spacing is not None:
            v = self.spike_spacing
            if not (isinstance(v, (int, float)) and np.isfinite(v) and 0 < v <= self.length):
                raise ValueError(f"spike_spacing must be None or in (0, length={self.length}] m, got {v!r}")
            if self.spike_every != 1:
                raise ValueError("give spike_spacing or spike_every, not both (spike_every counts links: "
                                 "set spike_spacing=None to use it)")
        if self.root not in ("middle", "base"):
            raise ValueError(f"root must be 'middle' or 'base', got {self.root!r}")
        for n in ("curl_radius", "curl_pitch", "spiky_curl_radius"):
            v = getattr(self, n)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"TargetConfig.{n} must be >= 0 and finite, got {v!r}")
        if not (0 <= self.curl_spread < 1):
            raise ValueError(f"curl_spread must be in [0, 1), got {self.curl_spread!r}")
        if self.arc_start not in ("chord", "tangent"):
            raise ValueError(f"arc_start must be 'chord' or 'tangent', got {self.arc_start!r}")
        if not isinstance(self.spike_spike_friction, (bool, np.bool_)):
            raise ValueError(f"spike_spike_friction must be True or False, got {self.spike_spike_friction!r}")

    @property
    def link_length(self) -> float:
        return self.length / self.n_links

    def spike_sites(self) -> list:
        """Where a spiky stem's spike pairs sit: one ``(link, u, k)`` per pair, base to tip, with
        ``u`` in (0, 1) the fraction of the link's length from its base end and ``k`` the pair's
        index along the stem (which sets its turn about the stem)."""
        if self.spike_spacing is None:
            return [(j, 0.5, j) for j in range(0, self.n_links, self.spike_every)]
        n = max(1, int(round(self.length / self.spike_spacing)))
        s = (np.arange(n) + 0.5) * self.n_links / n  # in links from the base
        j = np.minimum(np.floor(s).astype(int), self.n_links - 1)
        return [(int(jj), float(ss - jj), k) for k, (jj, ss) in enumerate(zip(j, s))]

    def rest_rotation(self, i: int, spiky: bool = False) -> np.ndarray:
        """(4,) quaternion (w, x, y, z) from link j to link j+1 of strand ``i`` at rest.

        A chain whose consecutive links all turn by the same rotation is a discrete
        helix: with the link along x, the rotation vector is l (tau, 0, kappa), with
        curvature kappa = a / (a^2 + b^2), torsion tau = b / (a^2 + b^2), a the helix
        radius and b = pitch / (2 pi).  Identity when the curl radius is 0.
        """
        radius = self.spiky_curl_radius if spiky else self.curl_radius
        if radius <= 0:
            return np.array([1.0, 0.0, 0.0, 0.0])
        rng = np.random.default_rng([0x7A6, int(i)])
        a = radius * (1 + self.curl_spread * rng.uniform(-1, 1))
        b = self.curl_pitch / (2 * np.pi) * (1 + self.curl_spread * rng.uniform(-1, 1)) * rng.choice([-1.0, 1.0])
        kappa, tau = a / (a * a + b * b), b / (a * a + b * b)
        w = self.link_length * np.array([tau, 0.0, kappa])
        ang = np.linalg.norm(w)
        return np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * w / ang])


#: Strongest magnet allowed, in grain weights.  Measured (30 non-spiky targets, 50 type-4
#: grains, range 50 mm): 20 stays healthy at fast and default (nothing escapes, penetration
#: ratio <= 0.94); 50 flung a body out of the world in the hold.  (With the earlier 15 mm range,
#: 50 was the limit and 200 flung grains out.)
MAX_MAGNET_STRENGTH = 20.0


@dataclass(frozen=True)
class MagnetConfig:
    """The electromagnet: a disk on a kinematic (mocap) carrier.

    Force law (MuJoCo has no magnetism; applied through ``xfrc_applied``): an
    energised magnet pulls each ferromagnetic grain vertically upward with

        F = strength * m_grain * g * exp(-d / range) * s(r),

    d the height of the grain's centre of mass below the disk face (clipped at
    0), r its horizontal distance from the disk axis, and s(r) = 1 inside the
    disk radius, exp(-(r - R) / range) outside.  ``strength`` is the pull at
    contact in multiples of the grain's weight.  Off: no force at all.

    The field of a disk magnet falls off over a length comparable to its radius,
    so ``range`` is 50 mm (radius 45 mm).  Measured with 100 type-4 grains on 50
    strands (fast preset): strength 8 and range 15 mm pulled only the top layer, which
    shot up at 1.5 to 1.8 m/s and flung 2 to 9 grains out of the container, while
    grains deep in the pile stayed; strength 4 and range 50 mm lifted 98 to 100 %
    of them, none flung.
    """

    radius: float = 0.045
    thickness: float = 0.010
    strength: float = 4.0
    range: float = 0.050
    approach_speed: float = 0.15     # m/s
    lift_speed: float = 0.40         # m/s
    #: m above the container rim, or above the settled pile's top where it heaps higher
    #: (``lift_from``), at the end of the lift: a strand hanging by its tip from the bottom of a
    #: 25 mm grain cluster clears it by 15 mm
    lift_height: float = 0.140
    #: what ``lift_height`` is measured from.  ``"pile"``: the higher of the rim and the settled
    #: pile's top (its highest link centre, ``Pile.top``); ``"rim"``: the rim (every pick until
    #: session 35).  They differ only on a pile that heaps above the rim (spiky piles of 150 and
    #: 200 strands with ``reference``'s spikes top out at 87 to 118 mm over the 60 mm rim): there a
    #: nest lifted to the rim's height still hung into the heap at the end of the hold (28 of 29
    #: lifted strands in one type-4 pick, session 34)
    lift_from: str = "pile"
    press_depth: float = 0.004       # m the face goes below the top grain: "full contact" presses the cluster
    #: m: the approach also stops (and holds its height) as soon as anything under the disk is
    #: pressed into it deeper than this: a kinematic disk would otherwise push into whatever it
    #: meets (8.5 mm into a strand trapped under it, measured)
    stop_penetration: float = 0.001
    #: m above the highest body under the disk when the approach starts.  20 mm here is what
    #: ``reference`` (and ``naive``) use; ``default`` and ``fast`` start 5 mm above: the
    #: disk's descent through the air costs pile steps and changes nothing but how long the
    #: pile settles (spiky 50/50 against reference: -0.012 +- 0.023 with 5 mm, 16 % less
    #: wall time; docs/performance.md).  ``fast`` kept 20 mm until session 19: at 6
    #: iterations and MuJoCo 4.0.1, with 5 mm one pick in 20 pressed a body 0.991 of the way
    #: through the disk (alarm 0.99), for 5 % of its time; at 10 iterations and 4.1.0 its
    #: deepest contact in 68 picks with 5 mm (50/50 and 20/20) was 0.86, and every pick was
    #: healthy
    start_clearance: float = 0.02

    def __post_init__(self):
        _check_positive(self, "radius", "thickness", "range", "approach_speed", "lift_speed", "lift_height",
                        "stop_penetration")
        if self.lift_from not in ("pile", "rim"):
            raise ValueError(f"MagnetConfig.lift_from must be 'pile' or 'rim', got {self.lift_from!r}")
        if not (np.isfinite(self.strength) and 0 <= self.strength <= MAX_MAGNET_STRENGTH):
            raise ValueError(f"magnet strength must be in [0, {MAX_MAGNET_STRENGTH}] grain weights, got {self.strength!r}")


@dataclass(frozen=True)
class ProtocolConfig:
    """Durations (s) and shaking of the picking protocol (paper 2.2.1 shakes 10 s;
    the presets shorten it, and the settled pile is cached anyway)."""

    pour_time: float = 0.6
    shake_time: float = 1.0
    shake_amplitude: float = 0.002   # m, horizontal
    shake_frequency: float = 10.0    # Hz
    settle_time: float = 0.4
    #: the drop's shortest duration after the last layer's release (s); the drop then runs on
    #: until no grain's velocity component exceeds ``drop_still_speed`` (at most 0.5 s more than the grains'
    #: fall time and this): on spiky 50/50 piles the grains came to rest after it (session 34)
    drop_settle_time: float = 0.25
    #: the speed (m/s) that no grain's velocity component may exceed for the drop to end (still grains)
    drop_still_speed: float = 0.03
    #: the gap (m) between the pile's surface and the lowest grain point where the drop places the
    #: grains; the rest of the drop height is the analytic free fall (or, without it, simulated)
    drop_gap: float = 0.002
    hold_time: float = 0.2
    #: how the count reads the end of the hold.  ``"clear"``: a target is picked when every link
    #: centre is 5 mm above the rim and it touches nothing of the pile: no chain of contacts
    #: between strands joins it to the floor or the container (``protocol.on_pile``; contacts
    #: through grains do not count).  ``"rim"``: the first condition alone (every pick until
    #: session 35).  A spiky pile of 150 or 200 strands heaps 27 to 58 mm above the 60 mm rim: 0
    #: to 11 (150) or 17 to 35 (200) of its strands pass ``"rim"`` before any pick (session 34),
    #: and a nest lifted from it can still hang into it (``MagnetConfig.lift_from``).  Below the
    #: rim they differ where a lifted strand still touches strands that rest on the pile.
    #: ``PickResult.n_on_pile``: the strands ``"rim"`` would count and ``"clear"`` does not
    pick_rule: str = "clear"
    #: during the pour the strands relax from their placed arcs into their rest curl over
    #: this time (s) (see ``protocol._curl_ramp``); at most ``pour_time``
    curl_time: float = 0.4
    max_approach_time: float = 1.0
    #: solve the grains' free fall analytically (exact: no air drag, no contacts on the way);
    #: False simulates it step by step (the naive build)
    analytic_free_fall: bool = True
    #: during the lift and the hold, freeze the part of the pile the lifted cluster has left
    #: behind for good (no contacts, held in place; see ``protocol._LeftBehind``): it cannot
    #: change the count, and its contacts were most of a hold step's cost.  Off in
    #: ``reference`` (the converged setting) and ``naive``
    freeze_left_behind: bool = False
    #: release the drop's grain column a layer at a time, each layer ``drop_height`` above what
    #: has already been released, so that every grain falls about the drop height (False: the
    #: whole column at once, its lowest grain ``drop_height`` above the pile, so the upper
    #: layers fall further: up to 0.86 m for 200 type-3 grains; ``benchmarks/drop_column.py``).
    #: On in every preset since pick physics 0.3.0 (the column inflated the picking ratio about
    #: twofold where it is tallest: docs/reproduction.md, section 4)
    drop_in_layers: bool = True

    def __post_init__(self):
        if not isinstance(self.drop_in_layers, (bool, np.bool_)):
            raise ValueError(f"ProtocolConfig.drop_in_layers must be True or False, got {self.drop_in_layers!r}")
        for n in ("pour_time", "shake_time", "settle_time", "drop_settle_time", "hold_time", "max_approach_time",
                  "curl_time", "drop_gap"):
            v = getattr(self, n)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"ProtocolConfig.{n} must be >= 0, got {v!r}")
        if self.pick_rule not in ("rim", "clear"):
            raise ValueError(f"ProtocolConfig.pick_rule must be 'rim' or 'clear', got {self.pick_rule!r}")
        if not (np.isfinite(self.drop_still_speed) and self.drop_still_speed > 0):
            raise ValueError(f"ProtocolConfig.drop_still_speed must be > 0 m/s, got {self.drop_still_speed!r}")
        if self.curl_time > self.pour_time:
            raise ValueError(f"curl_time ({self.curl_time!r} s) must be at most pour_time ({self.pour_time!r} s): "
                             "the strands relax into their curl during the pour")


@dataclass(frozen=True)
class HealthConfig:
    """Thresholds of the numerical health report."""

    max_speed: float = 5.0           # m/s; faster bodies count as an energy blow-up
    #: deepest allowed contact penetration as a fraction of the two geoms' combined
    #: half-thicknesses.  At 1 the centre lines of two capsules meet and one passes through
    #: the other (tunnelling); a capsule pair can never read more than 1, so the alarm rings
    #: at 0.99, within 1 % of that point.  Measured: pours, shakes and magnet presses reach
    #: 0.8 to 0.98 routinely at every preset (soft millimetre contacts); the report keeps the
    #: maximum (``max_penetration_ratio``) so that a user can apply a stricter bound.
    #: MuJoCo 4.0.1 caps a capsule-box depth there too (at radius + the box's half-size);
    #: 4.1.0 reports capsule-box depths up to 1.8x it (a spike deep in a wall box), and by that
    #: reading flagged spiky pours that 4.0.1 read at 0.82 to 0.98 (benchmarks/mujoco_version_probe.py):
    #: hence ``penetration_depth`` below
    max_penetration_ratio: float = 0.99
    #: what the alarm reads: "geometry" (capsule-box depths from the geoms' poses,
    #: ``geometric_penetration_ratio``: exact under any MuJoCo; every preset since session 18, with
    #: MuJoCo 4.1.0, whose contact depths over-read deep capsule-box contacts) or "contact"
    #: (MuJoCo's contact depths, ``max_penetration_ratio``; every row of sessions 2 to 17, which it
    #: keeps the keys of).  Both are always reported
    penetration_depth: str = "geometry"
    #: m, the world box is |x|,|y| < this, -0.01 < z < world_height: the floor's drawn half-size
    #: (0.3 m until pick physics 0.3.0 flagged a grain that fell off the magnet, bounced off the
    #: rim and slid to rest 0.302 m out as escaped, in 3 grid picks)
    world_half_width: float = 0.5
    world_height: float = 0.6

    def __post_init__(self):
        _check_positive(self, "max_speed", "max_penetration_ratio", "world_half_width", "world_height")
        if self.penetration_depth not in ("contact", "geometry"):
            raise ValueError(f"penetration_depth must be 'contact' or 'geometry', got {self.penetration_depth!r}")


#: The physics versions hashed into the keys (until 0.2.0 every key hashed the package version,
#: so a release that changed no physics retired every cache).  ``SETTLE_PHYSICS``: what settles
#: a pile or runs a granular experiment (pour, shake, vibrate); ``PICK_PHYSICS``: the pick (drop,
#: approach, magnet, lift, hold, count) and its result rows.  Bump one when its code changes what
#: it simulates.  Pick physics 0.3.0: the layered drop in every preset, the approach's stop height
#: read from the grains' current poses (it lagged one step), the world box widened to 0.5 m
SETTLE_PHYSICS = "0.2.0"
PICK_PHYSICS = "0.3.0"

#: The MuJoCo every cached pile and result row of sessions 2 to 17 was simulated with.  Another
#: MuJoCo simulates the same config otherwise (4.1.0 picked other counts of the same seeds,
#: docs/performance.md), so its version enters both keys: a cache or a row of one version is
#: never reused by another.  At this version it is left out, so that the recorded keys stand
#: (pyproject.toml pins 4.1.0 since session 18: its keys carry "+mujoco4.1.0").  Never change it:
#: a new value would give the new version's piles the old version's keys.
RECORDED_MUJOCO = "4.0.1"

#: Fields that cannot change a settled pile or a granular run (they act in the pick, or only
#: judge its health): :meth:`WorldConfig.settle_key` hashes them at these fixed values, so that
#: changing them keeps every cached pile and granular row.  (Older pick-only fields, the magnet's
#: and the drop's, stay in the settle key: pinning them now would retire the caches it keeps.)
_NOT_IN_SETTLE = {("protocol", "drop_in_layers"): False, ("health", "world_half_width"): 0.3,
                  ("protocol", "drop_still_speed"): 0.03, ("protocol", "drop_gap"): 0.002,
                  ("protocol", "pick_rule"): "rim", ("magnet", "lift_from"): "rim"}

#: Fields that act only in scenes with targets: hashed into pile keys (and pick keys), pinned at
#: these values in the settle key of the granular experiments, whose scenes hold no targets
_PILE_ONLY = {("container", "strand_wall_thickness"): None, ("targets", "arc_start"): "tangent",
              ("targets", "spike_spacing"): None, ("targets", "spike_spike_friction"): True}

#: Fields that act only on spiky strands, with the value that reproduces the physics recorded
#: before them: the keys of non-spiky piles and picks (:meth:`WorldConfig.key` with
#: ``target_type="non-spiky"``, :meth:`WorldConfig.pile_key`) hash them at it, so that a preset
#: that changes them keeps its non-spiky piles and rows (the physics of non-spiky strands is the same)
_SPIKY_ONLY = {("targets", "spike_spacing"): None, ("targets", "spike_spike_friction"): True}

#: Fields added after their configs' results were recorded, with the value that reproduces the
#: physics from before: at that value a field is left out of :meth:`WorldConfig.key`, so that
#: caches and result rows of configs that do not use it stay valid (tested).  Some are adopted:
#: every config now uses another value by default (``arc_start``, ``penetration_depth``, and since
#: session 35 ``pick_rule="clear"`` and ``lift_from="pile"``, which gave every preset new pick
#: keys); the old value still gives the old keys, so that the recorded rows can be told apart
_KEY_NEUTRAL = {("protocol", "freeze_left_behind"): False, ("solver", "settle_iterations"): None,
                ("container", "strand_wall_thickness"): None,
                ("solver", "impact_iterations"): None, ("solver", "impratio"): 1.0, ("solver", "noslip_iterations"): 0,
                ("protocol", "drop_in_layers"): False, ("health", "penetration_depth"): "contact",
                ("targets", "arc_start"): "tangent", ("targets", "spike_spacing"): None,
                ("targets", "spike_spike_friction"): True, ("protocol", "drop_still_speed"): 0.03,
                ("protocol", "drop_gap"): 0.002, ("protocol", "pick_rule"): "rim", ("magnet", "lift_from"): "rim"}


@dataclass(frozen=True)
class WorldConfig:
    """All constants of one world.  ``preset`` is informational."""

    preset: str = "default"
    solver: SolverConfig = field(default_factory=SolverConfig)
    container: ContainerConfig = field(default_factory=ContainerConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    magnet: MagnetConfig = field(default_factory=MagnetConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    health: HealthConfig = field(default_factory=HealthConfig)

    def replace(self, **changes) -> "WorldConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def _hashed(self) -> dict:
        """:meth:`to_dict` as the keys hash it: a ``spike_spacing`` that lays the spikes out as
        one pair a link does is hashed as None (the same stems, the same physics, the same key)."""
        d = self.to_dict()
        t = self.targets
        if t.spike_spacing is not None and t.spike_sites() == dataclasses.replace(t, spike_spacing=None).spike_sites():
            d["targets"]["spike_spacing"] = None
        return d

    def key(self, *parts, target_type: str | None = None) -> str:
        """Stable hash of every constant, the pick physics and the MuJoCo version (and
        ``parts``): the key of picks and of their result rows.  ``target_type`` (the picks'
        targets) ``"non-spiky"`` hashes the spiky-only constants (``_SPIKY_ONLY``) at their old
        values; None or ``"spiky"`` hashes them as they are."""
        d = self._hashed()
        if target_type == "non-spiky":
            for (sub, name), value in _SPIKY_ONLY.items():
                d[sub][name] = value
        return self._digest(PICK_PHYSICS, d, parts)

    def settle_key(self, *parts) -> str:
        """Stable hash of what a granular experiment depends on (and ``parts``): every constant
        but the pick-only ones of ``_NOT_IN_SETTLE`` and the pile-only ones of ``_PILE_ONLY``,
        the settle physics and the MuJoCo version."""
        return self._settle_digest(parts, {**_NOT_IN_SETTLE, **_PILE_ONLY})

    def _settle_digest(self, parts, pinned: dict) -> str:
        d = self._hashed()
        for (sub, name), value in pinned.items():
            d[sub][name] = value
        return self._digest(SETTLE_PHYSICS, d, parts)

    @staticmethod
    def _digest(version: str, d: dict, parts) -> str:
        for (sub, name), neutral in _KEY_NEUTRAL.items():
            if d[sub][name] == neutral:
                del d[sub][name]
        if mujoco.__version__ != RECORDED_MUJOCO:
            version = f"{version}+mujoco{mujoco.__version__}"
        blob = json.dumps([version, d, [str(p) for p in parts]], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]

    def pile_key(self, n_targets: int, target_type: str, seed: int) -> str:
        """The cache key of the settled pile (seed, target type, count) of this physics: the
        settle key's constants and the pile-only ones (the spiky-only ones of a spiky pile)."""
        pinned = {**_NOT_IN_SETTLE, **(_SPIKY_ONLY if target_type == "non-spiky" else {})}
        return self._settle_digest(("pile", n_targets, target_type, seed), pinned)


def _reference() -> WorldConfig:
    return WorldConfig(
        preset="reference",
        solver=SolverConfig(timestep=0.0005, iterations=50),
        targets=TargetConfig(n_links=20),
        protocol=ProtocolConfig(pour_time=0.8, shake_time=2.0, settle_time=0.5, drop_settle_time=0.35, hold_time=0.3),
    )


def _default() -> WorldConfig:
    # 10-link strands with reference's spike pair every 5 mm (TargetConfig.spike_spacing, session
    # 30): with a pair a link (half reference's spikes) default lifted whole spiky nests that
    # reference does not, +0.071 +- 0.062 over 72 spiky 50/50 episodes; with 5 mm -0.001 +- 0.014
    return WorldConfig(preset="default", solver=SolverConfig(settle_iterations=20),
                       magnet=MagnetConfig(start_clearance=0.005),
                       protocol=ProtocolConfig(freeze_left_behind=True))


def _fast() -> WorldConfig:
    return WorldConfig(
        preset="fast",
        # 10 PGS iterations since session 18 (6 before): with MuJoCo 4.1.0, 6 left a strand pair
        # at a penetration of 0.99 to 1.00 (flagged) in 1 of 8 spiky pours and 2 of 28 picks at 50/50,
        # and over-picked non-spiky targets by +0.27 +- 0.27 (24 episodes); 10 flagged none of 16
        # piles and 48 picks, +0.04 +- 0.27, for about 10 % more a pick (docs/performance.md, "Session 18")
        solver=SolverConfig(timestep=0.001, iterations=10),
        # 8 mm staves around the piles: at 4 mm 11 of 18 spiky piles threaded a strand through the
        # wall (session 14); the granular runs at fast keep 4 mm (and their rows)
        container=ContainerConfig(strand_wall_thickness=0.008),
        # the magnet starts 5 mm above the highest body under it, as in `default` (20 mm until
        # session 19): 7 to 16 % less a pick, 50/50 spiky +0.087 +- 0.094 against `reference`
        # (+0.128 at 20 mm), non-spiky -0.046 +- 0.244 (+0.040), all 48 picks healthy
        # (docs/performance.md, "Session 19")
        magnet=MagnetConfig(start_clearance=0.005),
        # 8 links, with reference's spike pair every 5 mm since session 30 (8 pairs a stem, 40 %
        # of reference's, before): at 20/20 spiky +0.348 +- 0.239 against reference with a pair a
        # link (9 whole nests of 20), -0.008 +- 0.141 with 5 mm (2, as reference)
        targets=TargetConfig(n_links=8),
        protocol=ProtocolConfig(shake_time=0.6, settle_time=0.3, drop_settle_time=0.2, hold_time=0.15,
                                freeze_left_behind=True),
    )


def _naive() -> WorldConfig:
    # The benchmarks' baseline: the same scene built without the speed work: every geom
    # collides with every other, strands rooted at their base (plain chains), MuJoCo's
    # default solver settings (100 iterations, pyramidal cone) except what stability needs
    # (PGS, implicitfast, 1 ms, stiff contacts), the free fall simulated.  Not for use: it is
    # what we measure against.
    return WorldConfig(
        preset="naive",
        solver=SolverConfig(iterations=100, cone="pyramidal", contact_filter=False, impact_substeps=1),
        targets=TargetConfig(root="base"),
        protocol=ProtocolConfig(analytic_free_fall=False),
    )


PRESETS = {"fast": _fast, "default": _default, "reference": _reference, "naive": _naive}


def default_config(preset: str = "default") -> WorldConfig:
    """The named fidelity preset: ``fast`` (RL training), ``default``, ``reference``
    (the converged setting errors are measured against), and ``naive`` (the
    unoptimised build the benchmarks measure speed-ups against)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    return PRESETS[preset]()

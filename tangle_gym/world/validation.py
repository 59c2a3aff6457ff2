"""Deterministic physics checks of a configuration, with exact or converged answers to compare to.

* :func:`elastica_cantilever` / :func:`cantilever_sag`: a strand clamped horizontally at
  one end sags under its own weight.  The exact static answer is the large-deflection
  elastica (a yarn strand sags far beyond the small-deflection regime: q L^4 / 8 EI is
  about 5 L), solved here as a boundary-value problem; the simulated chain of ball-jointed
  capsules is compared with it point by point.
* :func:`settling_energy_gain`: a settled pile left alone must only lose mechanical energy
  (contacts and joint damping dissipate); any gain is numerical.

Lengths in metres, energies in joules.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.integrate import solve_bvp

from .config import WorldConfig
from .protocol import Pile
from .scene import TARGET_TYPES, _add_target, build_scene, new_spec

__all__ = ["elastica_cantilever", "SagResult", "cantilever_sag", "settling_energy_gain"]


def elastica_cantilever(length: float, ei: float, q: float, n: int = 401):
    """Static shape of a cantilever (clamped horizontal at s = 0, free at s = L) under its
    own weight ``q`` (N/m), large deflections included.

    theta(s), the downward slope angle, solves EI theta'' = -q (L - s) cos(theta) with
    theta(0) = 0 and theta'(L) = 0 (no moment at the free end).

    Returns:
        (s, x, z): (n,) arc length, horizontal position and height (z <= 0) of the centre line.
    """
    if not (length > 0 and ei > 0 and q >= 0):
        raise ValueError("length and ei must be positive, q non-negative")
    s = np.linspace(0.0, length, n)
    c = q / ei

    def f(si, y):
        return np.vstack([y[1], -c * (length - si) * np.cos(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1]])

    # start from the hanging chain's shape (steep), which converges for soft and stiff strands alike
    guess = np.vstack([np.minimum(np.pi / 2, c * length**3 / 6 + 0 * s) * (1 - (1 - s / length) ** 2),
                       np.zeros_like(s)])
    sol = solve_bvp(f, bc, s, guess, tol=1e-8, max_nodes=100000)
    if not sol.success:
        raise RuntimeError(f"elastica did not converge: {sol.message}")
    th = sol.sol(s)[0]
    ds = np.diff(s)
    x = np.concatenate([[0.0], np.cumsum(ds * (np.cos(th[1:]) + np.cos(th[:-1])) / 2)])
    z = -np.concatenate([[0.0], np.cumsum(ds * (np.sin(th[1:]) + np.sin(th[:-1])) / 2)])
    return s, x, z


@dataclass
class SagResult:
    """Simulated against exact cantilever sag.

    Attributes:
        tip_sag: simulated tip drop below the clamp (m).
        exact_tip_sag: elastica tip drop (m).
        max_error: largest distance between simulated joint positions and the elastica at
            the same arc lengths (m).
        residual_speed: fastest link speed at the end (m/s); near 0 when static.
    """

    tip_sag: float
    exact_tip_sag: float
    max_error: float
    residual_speed: float

    @property
    def relative_error(self) -> float:
        return self.max_error / max(self.exact_tip_sag, 1e-12)


def cantilever_sag(cfg: WorldConfig, target_type: str = "non-spiky", settle_time: float = 3.0) -> SagResult:
    """Clamp one target strand horizontally, let it settle under gravity and compare it with
    :func:`elastica_cantilever` (same EI, weight per length from the built masses)."""
    if target_type not in TARGET_TYPES:
        raise ValueError(f"unknown target type {target_type!r}; known: {TARGET_TYPES}")
    spec = new_spec(cfg)
    height = cfg.targets.length + 0.05
    bodies = _add_target(spec, cfg, 0, target_type == "spiky", clamped=True)
    bodies[0].pos = [0, 0, height]
    m = spec.compile()
    # the static shape does not depend on damping: damp hard so that the swinging strand comes
    # to rest (its own joint damping barely damps a pendulum swing, and there is no air)
    m.dof_damping[:] *= 50.0
    d = mujoco.MjData(m)
    ids = np.array([b.id for b in bodies])
    steps = int(round(settle_time / m.opt.timestep))
    mujoco.mj_step(m, d, nstep=steps)
    mujoco.mj_forward(m, d)
    tc = cfg.targets
    L = tc.length
    # the built mass (spikes included) spread evenly over the length, as in the continuous elastica
    q = m.body_mass[ids].sum() * cfg.solver.gravity / L
    ei = tc.spiky_bending_stiffness if target_type == "spiky" else tc.bending_stiffness
    s, x, z = elastica_cantilever(L, ei, q)
    # joint positions (link origins) and the tip, at arc lengths j * l
    pts = np.vstack([d.xpos[ids], d.xpos[ids[-1]] + d.xmat[ids[-1]].reshape(3, 3)[:, 0] * tc.link_length])
    arc = np.arange(len(pts)) * tc.link_length
    ex = np.column_stack([np.interp(arc, s, x), np.interp(arc, s, z) + height])
    sim = np.column_stack([pts[:, 0], pts[:, 2]])
    err = float(np.linalg.norm(sim - ex, axis=1).max())
    vel = np.zeros(6)
    speed = 0.0
    for b in ids:
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        speed = max(speed, float(np.linalg.norm(vel[3:])))
    return SagResult(float(height - pts[-1, 2]), float(-z[-1]), err, speed)


def settling_energy_gain(cfg: WorldConfig, pile: Pile, duration: float = 0.3) -> dict:
    """Leave a settled pile alone for ``duration`` s and report any mechanical-energy gain.

    Returns:
        dict with ``gain`` (J, the largest rise of kinetic + potential + spring energy above
        its running minimum: 0 for a purely dissipative run), ``gain_lift`` (the same as the
        height in m by which lifting the whole pile would cost that energy) and ``drift``
        (J, final minus initial energy; negative is dissipation).
    """
    scene = build_scene(cfg, (), pile.n_targets, pile.target_type)
    m = scene.model
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    d = mujoco.MjData(m)
    d.qpos[: scene.n_target_qpos] = pile.qpos
    mujoco.mj_forward(m, d)
    every = 5
    n = max(int(round(duration / m.opt.timestep / every)), 1)
    e = np.empty(n + 1)
    e[0] = d.energy.sum()
    for k in range(n):
        mujoco.mj_step(m, d, nstep=every)
        mujoco.mj_forward(m, d)  # energy of the current state
        e[k + 1] = d.energy.sum()
    gain = float(np.max(e - np.minimum.accumulate(e)))
    mass = float(m.body_mass[scene.target_bodies].sum())
    return {"gain": gain, "gain_lift": gain / (mass * cfg.solver.gravity), "drift": float(e[-1] - e[0])}

"""Granular scenes without targets: pour grains into a cylinder and vibrate it (paper 2.1).

Used by the packing and entanglement experiments.  The grains start in a column of
non-overlapping random poses above the container floor (the same vectorised placement as a
pick's drop), fall in, and the container is then vibrated vertically, z(t) = A sin(2 pi f t),
for whole periods.  All lengths in metres, times in seconds.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .config import WorldConfig
from .health import HealthMonitor, HealthReport
from .protocol import _place_grains, _run, grain_polylines
from .scene import build_scene

__all__ = ["GranularResult", "pour_and_vibrate"]


@dataclass
class GranularResult:
    """Outcome of :func:`pour_and_vibrate`.

    Attributes:
        com_z: (N,) heights of the grains' centres of mass above the container floor (m).
        masses: (N,) grain masses (kg).
        volume: total grain volume V_g as simulated (m^3; mass / density of each grain).
        polylines: final world-frame centre lines, one (V_i, 3) array per grain (m).
        samples: (t, polylines) taken every ``sample_every`` s of the vibration (t from its start).
        health: per-phase :class:`HealthReport`.
        sim_time, wall_time: seconds.
    """

    com_z: np.ndarray
    masses: np.ndarray
    volume: float
    polylines: list
    health: HealthReport
    sim_time: float
    wall_time: float
    samples: list = field(default_factory=list)


def pour_and_vibrate(cfg: WorldConfig, grain_specs, container_diameter: float, container_height: float, seed: int,
                     vibrate_time: float = 10.0, amplitude: float = 0.0005, frequency: float = 30.0,
                     settle_time: float = 0.3, sample_every: float | None = None) -> GranularResult:
    """Pour ``grain_specs`` into a cylinder (inner diameter, height in m), vibrate and settle.

    Args:
        cfg: world constants; its container is replaced by the given cylinder.
        grain_specs: one :class:`GrainSpec` per grain.
        seed: seeds the grains' initial poses.
        vibrate_time: vibration duration (s; rounded to whole periods; 0: none).
        amplitude, frequency: vertical vibration (m, Hz).
        settle_time: rest after the vibration (s).
        sample_every: record the grains' centre lines this often during the vibration (s).
    """
    grain_specs = list(grain_specs)
    if not grain_specs:
        raise ValueError("pour_and_vibrate needs at least one grain")
    for name, v in (("container_diameter", container_diameter), ("container_height", container_height)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive (m), got {v!r}")
    if not (np.isfinite(amplitude) and amplitude >= 0 and np.isfinite(frequency) and frequency > 0):
        raise ValueError("amplitude must be >= 0 (m) and frequency > 0 (Hz)")
    if not (np.isfinite(vibrate_time) and vibrate_time >= 0):
        raise ValueError(f"vibrate_time must be >= 0 (s), got {vibrate_time!r}")
    t0 = time.perf_counter()
    cfg = cfg.replace(container=dataclasses.replace(cfg.container, diameter=float(container_diameter),
                                                    height=float(container_height)),
                      health=dataclasses.replace(cfg.health, world_height=max(cfg.health.world_height, 2.0)))
    scene = build_scene(cfg, grain_specs, 0, None)
    m = scene.model
    data = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    pos, quat = _place_grains(scene, rng, 0.002)
    # a tall column falls fast by itself: a blow-up is a speed above free fall from its top (+1 m/s)
    v_fall = float(np.sqrt(2 * cfg.solver.gravity * max(float(pos[:, 2].max()), 0.0)))
    if v_fall + 1.0 > cfg.health.max_speed:
        cfg = cfg.replace(health=dataclasses.replace(cfg.health, max_speed=v_fall + 1.0))
        scene.cfg = cfg
    for i in range(scene.n_grains):
        a = scene.grain_qadr[i]
        data.qpos[a:a + 3] = pos[i]
        data.qpos[a + 3:a + 7] = quat[i]
    mujoco.mj_forward(m, data)
    mon = HealthMonitor(scene)
    rep = HealthReport()
    g = cfg.solver.gravity
    gd = scene.grain_dadr[:, None] + np.arange(3)

    def still(d):
        return float(np.abs(d.qvel[gd]).max()) < 0.05

    t_fall = np.sqrt(2 * max(float(pos[:, 2].max()), 0.01) / g)
    def impacting(d):
        return float(np.abs(d.qvel[gd]).max()) > cfg.solver.impact_speed

    sim = _run(scene, data, mon, "pour", t_fall + 1.5, rep, until=still, min_time=t_fall + 0.2, fine_while=impacting)
    ci = scene.container_mocap
    samples = []
    state = {"next": 0.0}

    def vibrate(d, t):
        d.mocap_pos[ci, 2] = amplitude * np.sin(2 * np.pi * frequency * t)
        if sample_every and t >= state["next"]:
            samples.append((t, grain_polylines(scene, d)))
            state["next"] += sample_every

    n_periods = int(round(vibrate_time * frequency))
    if n_periods:
        sim += _run(scene, data, mon, "vibrate", n_periods / frequency, rep, control=vibrate)
    data.mocap_pos[ci] = 0.0
    sim += _run(scene, data, mon, "settle", settle_time, rep)
    mujoco.mj_kinematics(m, data)
    masses = m.body_mass[scene.grain_body].copy()
    volume = float(sum(mass / gs.material.density for mass, gs in zip(masses, grain_specs)))
    return GranularResult(com_z=data.xipos[scene.grain_body, 2].copy(), masses=masses, volume=volume,
                          polylines=grain_polylines(scene, data), health=rep, sim_time=sim,
                          wall_time=time.perf_counter() - t0, samples=samples)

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
from .scene import Scene, build_scene

__all__ = ["GranularResult", "pour_and_vibrate", "EscapeResult", "hourglass_escape"]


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


def _pour(scene: Scene, seed: int, z_floor: float, tilt_max_deg: float = 35.0, batch_drop: float | None = None):
    """Place the scene's grains in a random column above ``z_floor`` and let them fall and come to
    rest.  With ``batch_drop`` (m) and a column taller than that, the column is released in
    batches of layers (see :func:`_pour_in_batches`).  Returns (data, monitor, report, simulated
    seconds)."""
    m = scene.model
    data = mujoco.MjData(m)
    if not (np.isfinite(tilt_max_deg) and tilt_max_deg >= 0):
        raise ValueError(f"pour_tilt_deg must be a non-negative angle (degrees), got {tilt_max_deg!r}")
    if batch_drop is not None and not (np.isfinite(batch_drop) and batch_drop > 0):
        raise ValueError(f"pour_batch_drop must be None or a positive height (m), got {batch_drop!r}")
    pos, quat = _place_grains(scene, np.random.default_rng(seed), z_floor + 0.002, tilt_max_deg=tilt_max_deg)
    if batch_drop is not None and float(pos[:, 2].max()) - z_floor > batch_drop:
        return _pour_in_batches(scene, data, pos, quat, z_floor, batch_drop)
    drop = max(float(pos[:, 2].max()) - z_floor, 0.0)
    cfg = _allow_free_fall(scene, drop)
    for i in range(scene.n_grains):
        a = scene.grain_qadr[i]
        data.qpos[a:a + 3] = pos[i]
        data.qpos[a + 3:a + 7] = quat[i]
    mujoco.mj_forward(m, data)
    mon = HealthMonitor(scene)
    rep = HealthReport()
    still, impacting = _speed_tests(scene.grain_dadr, cfg)
    t_fall = np.sqrt(2 * max(drop, 0.01) / cfg.solver.gravity)
    sim = _run(scene, data, mon, "pour", t_fall + 1.5, rep, until=still, min_time=t_fall + 0.2, fine_while=impacting)
    return data, mon, rep, sim


def _allow_free_fall(scene: Scene, drop: float) -> WorldConfig:
    """A poured grain falls fast by itself: a speed blow-up is one above free fall from ``drop``
    (m) plus 1 m/s.  Raises the scene's health bound to that where it is lower; returns the
    scene's config."""
    cfg = scene.cfg
    v_fall = float(np.sqrt(2 * cfg.solver.gravity * drop))
    if v_fall + 1.0 > cfg.health.max_speed:
        scene.cfg = cfg.replace(health=dataclasses.replace(cfg.health, max_speed=v_fall + 1.0))
    return scene.cfg


def _speed_tests(dof_adr: np.ndarray, cfg: WorldConfig):
    """``still(d)`` (every grain slower than 0.05 m/s) and ``impacting(d)`` (one faster than
    ``SolverConfig.impact_speed``) for the grains whose free joints start at ``dof_adr``."""
    lin = np.asarray(dof_adr)[:, None] + np.arange(3)

    def still(d):
        return float(np.abs(d.qvel[lin]).max()) < 0.05

    def impacting(d):
        return float(np.abs(d.qvel[lin]).max()) > cfg.solver.impact_speed

    return still, impacting


def _pour_in_batches(scene: Scene, data, pos: np.ndarray, quat: np.ndarray, z_floor: float, batch_drop: float):
    """The column of :func:`_pour` released a batch of layers at a time: each batch (the lowest
    grains left whose centres lie within ``batch_drop`` minus a grain's diameter of the lowest)
    is moved down until its lowest possible point is 2 mm above the highest grain top already
    poured, falls and comes to rest (a ``pour`` phase each) before the next.  Grains not yet
    released wait without colliding, held still at the world's centre line below its ceiling.
    No grain falls more than about ``batch_drop``."""
    from .protocol import _grain_extent, _grain_tops, _WaitingGrains

    ext = _grain_extent(scene)
    cfg = _allow_free_fall(scene, batch_drop + 2 * ext.max())
    park = [0.0, 0.0, 0.9 * cfg.health.world_height, 1.0, 0.0, 0.0, 0.0]
    left = list(np.argsort(pos[:, 2], kind="stable"))
    waiting = _WaitingGrains(scene, range(scene.n_grains))
    data.qpos[waiting.hq] = park
    mon = HealthMonitor(scene)
    rep = HealthReport()
    sim = 0.0
    top = z_floor
    try:
        while left:
            z0 = pos[left[0], 2]
            batch = [i for i in left if pos[i, 2] - z0 <= max(batch_drop - 2 * ext.max(), 0.0)] or left[:1]
            left = left[len(batch):]
            shift = top + 0.002 - float(min(pos[i, 2] - ext[i] for i in batch))
            waiting.release(batch)
            for i in batch:
                data.qpos[waiting.hq[i]] = [*(pos[i] + [0, 0, shift]), *quat[i]]
                data.qvel[waiting.hv[i]] = 0.0
            mujoco.mj_forward(scene.model, data)
            waiting.snapshot(data)
            still, impacting = _speed_tests(scene.grain_dadr[~waiting.waiting], cfg)
            drop = float(max(pos[i, 2] for i in batch) + shift - top)
            t_fall = np.sqrt(2 * max(drop, 0.01) / cfg.solver.gravity)
            sim += _run(scene, data, mon, "pour", t_fall + 1.5, rep, control=waiting.hold if left else None,
                        until=still, min_time=t_fall + 0.2, fine_while=impacting)
            mujoco.mj_kinematics(scene.model, data)
            top = max(top, float(_grain_tops(scene, data, np.flatnonzero(~waiting.waiting)).max()))
    finally:
        waiting.restore()
    return data, mon, rep, sim


def pour_and_vibrate(cfg: WorldConfig, grain_specs, container_diameter: float, container_height: float, seed: int,
                     vibrate_time: float = 10.0, amplitude: float = 0.0005, frequency: float = 30.0,
                     settle_time: float = 0.3, sample_every: float | None = None,
                     pour_tilt_deg: float = 35.0, pour_batch_drop: float | None = None) -> GranularResult:
    """Pour ``grain_specs`` into a cylinder (inner diameter, height in m), vibrate and settle.

    Args:
        cfg: world constants; its container is replaced by the given cylinder.
        grain_specs: one :class:`GrainSpec` per grain.
        seed: seeds the grains' initial poses.
        vibrate_time: vibration duration (s; rounded to whole periods; 0: none).
        amplitude, frequency: vertical vibration (m, Hz).
        settle_time: rest after the vibration (s).
        sample_every: record the grains' centre lines this often during the vibration (s).
        pour_tilt_deg: the grains are poured with a tilt of up to this from the horizontal
            (degrees; 90 or more: uniformly random orientations).
        pour_batch_drop: release the poured column in batches so that no grain falls more than
            about this (m); None (the experiments so far): all at once, from the top of a
            column that reaches metres in a narrow container (docs/reproduction.md, section 1).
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
    data, mon, rep, sim = _pour(scene, seed, 0.0, pour_tilt_deg, pour_batch_drop)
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


@dataclass
class EscapeResult:
    """Outcome of :func:`hourglass_escape`.

    Attributes:
        t: (S,) sample times from the opening of the funnel (s).
        n_escaped: (S,) grains whose centre of mass is below the funnel's lower plate.
        n_grains: grains poured.
        packing_fraction: of the poured pile in the upper chamber before opening
            (G_h = 2 z_com above its floor; V_g = grains x segments x segment volume).
        health: per-phase :class:`HealthReport`.
        sim_time, wall_time: seconds.
    """

    t: np.ndarray
    n_escaped: np.ndarray
    n_grains: int
    packing_fraction: float
    health: HealthReport
    sim_time: float
    wall_time: float


def hourglass_escape(cfg: WorldConfig, grain_specs, d_c: float, d_h: float, seed: int, vibrate_time: float = 10.0,
                     amplitude: float = 0.0005, frequency: float = 30.0, sample_every: float = 0.1,
                     chamber_height: float | None = None, pour_tilt_deg: float = 35.0,
                     funnel_length: float | None = None, pour_batch_drop: float | None = None) -> EscapeResult:
    """Pour grains into the closed upper chamber of an hourglass (both chambers ``d_c`` wide,
    funnel ``d_h``, ``funnel_length`` long: default half the largest grain diameter), open the
    funnel, vibrate vertically and count the escaped grains over time.  ``pour_tilt_deg`` and
    ``pour_batch_drop`` as for :func:`pour_and_vibrate`."""
    from ..geometry import packing_fraction, pile_height
    from .scene import hourglass

    grain_specs = list(grain_specs)
    if not grain_specs:
        raise ValueError("hourglass_escape needs at least one grain")
    if not (np.isfinite(d_c) and np.isfinite(d_h) and 0 < d_h < d_c):
        raise ValueError(f"need 0 < d_h < d_c (m), got d_h={d_h!r}, d_c={d_c!r}")
    if not (np.isfinite(vibrate_time) and vibrate_time > 0 and sample_every > 0):
        raise ValueError("vibrate_time and sample_every must be positive (s)")
    t0 = time.perf_counter()
    d_g = max(gs.diameter for gs in grain_specs)
    h = chamber_height if chamber_height is not None else max(0.1, 8 * d_g)
    box = hourglass(d_c, d_h, h, h, 0.5 * d_g if funnel_length is None else float(funnel_length))
    cfg = cfg.replace(container=dataclasses.replace(cfg.container, diameter=float(d_c), height=float(2 * h)),
                      health=dataclasses.replace(cfg.health, world_height=max(cfg.health.world_height, 3.0)))
    scene = build_scene(cfg, grain_specs, 0, None, container=box)
    m = scene.model
    z_floor = box.floor_of_upper(cfg)
    data, mon, rep, sim = _pour(scene, seed, z_floor, pour_tilt_deg, pour_batch_drop)
    mujoco.mj_kinematics(m, data)
    com = data.xipos[scene.grain_body, 2]
    upper = com > z_floor
    vol = float(sum(gs.volume for gs in grain_specs))
    pf = packing_fraction(vol, d_c, pile_height(com[upper], floor_z=z_floor)) if upper.any() else float("nan")
    data.mocap_pos[scene.lid_mocap, 0] += 1.0  # open the funnel
    ci = scene.container_mocap
    ts, counts = [0.0], [int((com < box.z_escape).sum())]
    state = {"next": sample_every}

    def vibrate(d, t):
        d.mocap_pos[ci, 2] = amplitude * np.sin(2 * np.pi * frequency * t)
        if t >= state["next"] - 1e-12:
            ts.append(t)
            counts.append(int((d.xipos[scene.grain_body, 2] < box.z_escape).sum()))
            state["next"] += sample_every

    n_periods = max(int(round(vibrate_time * frequency)), 1)
    sim += _run(scene, data, mon, "vibrate", n_periods / frequency, rep, control=vibrate)
    mujoco.mj_kinematics(m, data)
    ts.append(n_periods / frequency)
    counts.append(int((data.xipos[scene.grain_body, 2] < box.z_escape).sum()))
    return EscapeResult(np.array(ts), np.array(counts), scene.n_grains, float(pf), rep, sim,
                        time.perf_counter() - t0)

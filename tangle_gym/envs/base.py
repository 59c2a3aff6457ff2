"""Shared machinery of the picking envs: action coding, observation, rendering.

Not an env itself; see ``pick_v0.py``, ``bin_pick_v0.py`` and ``quota_v0.py``.
"""
from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..geometry import MATERIALS, GrainSpec, Material
from ..world import (CAMERAS, DROP_HEIGHT_RANGE, DWELL_RANGE, ENERGISE_DELAY_RANGE, GRAIN_COUNT_RANGE, OFFSCREEN,
                     TARGET_TYPES, PickParams, World)

__all__ = ["ACTION_NAMES", "PickEnvBase"]

#: Order of the components of the native Box action.
ACTION_NAMES = ("drop_height", "grain_type", "grain_count", "energise_delay", "dwell")
_TARGET_CHOICES = TARGET_TYPES + ("mix",)


def _check_range(name, rng, lo, hi, integer=False):
    a, b = rng
    if integer and (int(a) != a or int(b) != b):
        raise ValueError(f"{name} must be integers, got {rng}")
    if not (np.isfinite(a) and np.isfinite(b) and lo <= a <= b <= hi):
        raise ValueError(f"{name} must satisfy {lo} <= low <= high <= {hi}, got {rng}")
    return (int(a), int(b)) if integer else (float(a), float(b))


class PickEnvBase(gym.Env):
    """Base of the picking envs (see the concrete envs' docstrings for the spec)."""

    metadata = {"render_modes": ["rgb_array", "depth_array"], "render_fps": 30}

    def __init__(
        self,
        target_type: str = "mix",
        n_targets_range=(50, 50),
        preset="fast",
        grain_material="steel",
        max_grain_type: int = 4,
        grain_count_range=GRAIN_COUNT_RANGE,
        drop_height_range=DROP_HEIGHT_RANGE,
        energise_delay_range=ENERGISE_DELAY_RANGE,
        dwell_range=DWELL_RANGE,
        segment_length: float = 0.010,
        segment_thickness: float = 0.0015,
        pile_pool: int = 16,
        height_map_size: int = 0,
        cache_dir=None,
        render_mode=None,
        width: int = 480,
        height: int = 360,
        camera: str = "side",
        report_wall_time: bool = False,
    ):
        if target_type not in _TARGET_CHOICES:
            raise ValueError(f"target_type must be one of {_TARGET_CHOICES}, got {target_type!r}")
        self.target_type = target_type
        self.n_targets_range = _check_range("n_targets_range", n_targets_range, 1, 400, integer=True)
        if isinstance(grain_material, str):
            if grain_material not in MATERIALS:
                raise ValueError(f"unknown grain material {grain_material!r}; known: {sorted(MATERIALS)}")
            grain_material = MATERIALS[grain_material]
        if not isinstance(grain_material, Material):
            raise TypeError("grain_material must be a material name or a Material")
        self.grain_material = grain_material
        if isinstance(max_grain_type, bool) or int(max_grain_type) != max_grain_type or not 0 <= max_grain_type <= 8:
            raise ValueError(f"max_grain_type must be an integer in [0, 8], got {max_grain_type!r}")
        self.max_grain_type = int(max_grain_type)
        self.grain_count_range = _check_range("grain_count_range", grain_count_range, *GRAIN_COUNT_RANGE, integer=True)
        self.drop_height_range = _check_range("drop_height_range", drop_height_range, *DROP_HEIGHT_RANGE)
        self.energise_delay_range = _check_range("energise_delay_range", energise_delay_range, *ENERGISE_DELAY_RANGE)
        self.dwell_range = _check_range("dwell_range", dwell_range, *DWELL_RANGE)
        GrainSpec(0, segment_length, segment_thickness)  # validates the lengths
        self.segment_length, self.segment_thickness = float(segment_length), float(segment_thickness)
        if int(pile_pool) != pile_pool or pile_pool < 1:
            raise ValueError(f"pile_pool must be a positive integer, got {pile_pool!r}")
        self.pile_pool = int(pile_pool)
        if int(height_map_size) != height_map_size or not 0 <= height_map_size <= 32:
            raise ValueError(f"height_map_size must be an integer in [0, 32], got {height_map_size!r}")
        self.height_map_size = int(height_map_size)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        # the scenes' offscreen buffer is 640 x 480 (world/scene.py) and their cameras are named; a
        # bad size or name would otherwise fail only at the first render, inside MuJoCo's renderer
        for name, v, hi in (("width", width, OFFSCREEN[0]), ("height", height, OFFSCREEN[1])):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= hi:
                raise ValueError(f"{name} must be an integer in [1, {hi}] (pixels), got {v!r}")
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        self.width, self.height, self.camera = int(width), int(height), camera
        # wall time differs run to run; Gymnasium's determinism checks compare infos exactly
        self.report_wall_time = bool(report_wall_time)
        self.last_wall_time = None
        self.world = World(preset, cache_dir=cache_dir)
        self.preset = self.world.cfg.preset

        self.action_space = spaces.Box(-1.0, 1.0, shape=(len(ACTION_NAMES),), dtype=np.float32)
        # every component is a flag, a fraction or a height in metres (world height < 1 m)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self._obs_size(),), dtype=np.float32)
        self._pile = None
        self._needs_reset = True
        self._last = None  # (scene, qpos, mocap) of the last simulated state, for rendering
        self._renderer = None

    # ------------------------------------------------------------ actions
    def _lin(self, u, rng):
        return rng[0] + (float(u) + 1.0) * 0.5 * (rng[1] - rng[0])

    def _inv(self, x, rng):
        return 0.0 if rng[1] == rng[0] else 2.0 * (x - rng[0]) / (rng[1] - rng[0]) - 1.0

    def decode_action(self, action) -> dict:
        """Native action (5,) in [-1, 1] -> physical parameters.

        Returns a dict: ``drop_height`` (m), ``grain_type`` (N_c, int),
        ``grain_count`` (int), ``energise_delay`` (s), ``dwell`` (s).  Values
        outside [-1, 1] are clipped (see :meth:`validate_action`).
        """
        a = np.clip(self.validate_action(action), -1.0, 1.0)
        return {
            "drop_height": self._lin(a[0], self.drop_height_range),
            "grain_type": int(np.clip(np.rint(self._lin(a[1], (0, self.max_grain_type))), 0, self.max_grain_type)),
            "grain_count": int(np.clip(np.rint(self._lin(a[2], self.grain_count_range)), *self.grain_count_range)),
            "energise_delay": self._lin(a[3], self.energise_delay_range),
            "dwell": self._lin(a[4], self.dwell_range),
        }

    def encode_action(self, drop_height, grain_type, grain_count, energise_delay=0.0, dwell=0.1) -> np.ndarray:
        """Physical parameters -> native float32 action; out-of-range values raise ValueError."""
        checks = (("drop_height", drop_height, self.drop_height_range),
                  ("grain_type", grain_type, (0, self.max_grain_type)),
                  ("grain_count", grain_count, self.grain_count_range),
                  ("energise_delay", energise_delay, self.energise_delay_range),
                  ("dwell", dwell, self.dwell_range))
        out = []
        for name, v, rng in checks:
            if not (np.isfinite(v) and rng[0] - 1e-12 <= v <= rng[1] + 1e-12):
                raise ValueError(f"{name}={v!r} outside {rng}")
            out.append(self._inv(float(v), rng))
        return np.asarray(out, dtype=np.float32)

    def validate_action(self, action) -> np.ndarray:
        """Shape, dtype and finiteness checks; clear errors instead of a crash deep in MuJoCo."""
        if np.iscomplexobj(action):
            raise ValueError(f"action must be real, got complex values {action!r}")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"action must be numeric with shape {self.action_space.shape}, got {action!r}") from e
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} (order {ACTION_NAMES}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a}")
        return a

    # ------------------------------------------------------------ observation
    def _obs_size(self) -> int:
        return 4 + self.height_map_size**2 + self._extra_obs_size()

    def _extra_obs_size(self) -> int:
        return 0

    def _extra_obs(self) -> list:
        return []

    def _observation(self) -> np.ndarray:
        """[is_non_spiky, is_spiky, n_targets / 400, pile top (m), height map (k*k, m)..., extras]."""
        p = self._pile
        tt = p.target_type if p is not None else None
        base = [float(tt == "non-spiky"), float(tt == "spiky"), (p.n_targets if p else 0) / 400.0,
                p.top if p else 0.0]
        hm = self._height_map() if self.height_map_size else []
        return np.clip(np.asarray(base + list(hm) + self._extra_obs(), dtype=np.float32), 0.0, 1.0)

    def _height_map(self) -> np.ndarray:
        """Coarse k x k map (row-major, y then x) of the highest target link over the container (m)."""
        k = self.height_map_size
        out = np.zeros((k, k))
        p = self._pile
        if p is None:
            return out.ravel()
        links = self._pile_links
        r = self.world.cfg.container.diameter / 2
        ij = np.clip(((links[:, :2] + r) / (2 * r) * k).astype(int), 0, k - 1)
        np.maximum.at(out, (ij[:, 1], ij[:, 0]), links[:, 2])
        return out.ravel()

    # ------------------------------------------------------------ episodes
    def _draw_pile(self):
        rng = self.np_random
        tt = self.target_type if self.target_type != "mix" else TARGET_TYPES[int(rng.integers(2))]
        n = int(rng.integers(self.n_targets_range[0], self.n_targets_range[1] + 1))
        seed = int(rng.integers(self.pile_pool))
        self._set_pile(self.world.pile(seed, tt, n))

    def _set_pile(self, pile):
        self._pile = pile
        self._pile_links = None
        if pile is not None and self.height_map_size:
            sc = self.world.build((), pile.n_targets, pile.target_type)
            import mujoco

            d = mujoco.MjData(sc.model)
            d.qpos[: sc.n_target_qpos] = pile.qpos
            mujoco.mj_kinematics(sc.model, d)
            self._pile_links = d.xipos[sc.target_bodies].reshape(-1, 3).copy()

    def _pick(self, action):
        """Run one pick on the current pile. Returns (result, info)."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step() (and again after the episode ends)")
        raw = self.validate_action(action)
        clipped = bool(np.any(np.abs(raw) > 1.0))
        phys = self.decode_action(raw)
        spec = GrainSpec(phys["grain_type"], self.segment_length, self.segment_thickness, material=self.grain_material)
        params = PickParams(spec, phys["grain_count"], phys["drop_height"], phys["energise_delay"], phys["dwell"])
        seed = int(self.np_random.integers(2**31 - 1))
        t0 = time.perf_counter()
        frames = [] if self._recording else None
        res = self.world.pick(self._pile, params, seed, observer=self._observer(frames) if frames is not None else None)
        self.last_frames = frames
        info = {
            "picked": res.n_picked,
            "picking_ratio": res.picking_ratio,
            "n_targets": self._pile.n_targets,
            "target_type": self._pile.target_type,
            "grains_used": params.grain_count,
            "grains_lifted": res.grains_lifted,
            "grains_lost": res.grains_lost,
            "action": phys,
            "action_clipped": clipped,
            "sim_time": res.sim_time,
            "health_ok": res.health.ok and self._pile.health.ok,
            "health": {"pick": res.health.to_dict(), "pile": self._pile.health.to_dict()},
            "pile_seed": self._pile.seed,
            "picked_mask": res.picked.copy(),
            "left_behind": int(res.left_behind.sum()),
            "on_pile": res.n_on_pile,
        }
        self.last_wall_time = time.perf_counter() - t0
        if self.report_wall_time:
            info["wall_time"] = self.last_wall_time
        self._last, self._last_pile, self._last_params = res, self._pile, params
        return res, info

    # ------------------------------------------------------------ rendering
    _recording = False
    last_frames = None

    def record_next_pick(self, every: int = 3):
        """Capture rgb frames (every ``every`` samples of 10 steps) of the next pick into ``last_frames``."""
        self._recording = True
        self._record_every = int(every)

    def _observer(self, frames):
        state = {"k": 0}

        def obs(phase, scene, data):
            state["k"] += 1
            if state["k"] % self._record_every == 0:
                frames.append(self._render_data(scene, data, depth=False))
        return obs

    def _render_data(self, scene, data, depth: bool):
        import mujoco

        if self._renderer is None or self._renderer_model is not scene.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(scene.model, self.height, self.width)
            self._renderer_model = scene.model
        r = self._renderer
        if depth:
            r.enable_depth_rendering()
        else:
            r.disable_depth_rendering()
        r.update_scene(data, camera=self.camera)
        return r.render().copy()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to the env")
            return None
        import mujoco

        if self._pile is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._last is not None:
            sc = self.world.scene(self._last_pile, self._last_params)
            d = mujoco.MjData(sc.model)
            d.qpos[:] = self._last.final_qpos
            d.mocap_pos[:] = self._last.final_mocap
        else:
            sc = self.world.build((), self._pile.n_targets, self._pile.target_type)
            d = mujoco.MjData(sc.model)
            d.qpos[: sc.n_target_qpos] = self._pile.qpos
        mujoco.mj_forward(sc.model, d)
        return self._render_data(sc, d, depth=self.render_mode == "depth_array")

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

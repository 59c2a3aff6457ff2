"""The world's public API: one object per configuration, with its caches.

    world = World("default")                  # or World(cfg)
    pile = world.pile(seed=0, target_type="spiky", n_targets=50)   # cached
    result = world.pick(pile, PickParams(GrainSpec(4), grain_count=50), seed=1)

Settled piles are cached in memory (LRU) and, when ``cache_dir`` is given (or
``TANGLE_GYM_CACHE`` is set), on disk as ``.npz`` files whose names are the
cache key: a hash of the physics version, the MuJoCo version, every physical constant
and (seed, target type, target count).  Compiled pick scenes are cached in memory
by (targets, grains).
"""
from __future__ import annotations

import json
import os
from collections import OrderedDict
from pathlib import Path

import mujoco
import numpy as np

from .config import WorldConfig, default_config
from .health import HealthMonitor, HealthReport, PhaseHealth
from .protocol import Pile, PickParams, PickResult, make_pile, pick, pick_scene
from .scene import Scene, build_scene

__all__ = ["World"]


class World:
    """Simulation front-end for the envs and experiments.

    Args:
        config: a preset name (``"fast"``, ``"default"``, ``"reference"``) or a
            :class:`WorldConfig`.
        cache_dir: folder for the on-disk pile cache (None: memory only, or
            ``$TANGLE_GYM_CACHE`` when set).
        max_piles: piles kept in memory.
        max_scenes: compiled pick scenes kept in memory.
    """

    def __init__(self, config="default", cache_dir=None, max_piles: int = 64, max_scenes: int = 8):
        self.cfg = default_config(config) if isinstance(config, str) else config
        if not isinstance(self.cfg, WorldConfig):
            raise TypeError(f"config must be a preset name or a WorldConfig, got {type(config).__name__}")
        cache_dir = cache_dir if cache_dir is not None else os.environ.get("TANGLE_GYM_CACHE")
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._piles: OrderedDict = OrderedDict()
        self._scenes: OrderedDict = OrderedDict()
        self.max_piles, self.max_scenes = max_piles, max_scenes
        self.pile_hits = self.pile_misses = 0

    # ------------------------------------------------------------------ piles
    def pile(self, seed: int, target_type: str, n_targets: int) -> Pile:
        """The settled pile for (seed, target type, count), from a cache when possible."""
        key = self.cfg.pile_key(n_targets, target_type, seed)
        if key in self._piles:
            self._piles.move_to_end(key)
            self.pile_hits += 1
            return self._piles[key]
        pile = self._load(key)
        if pile is None:
            self.pile_misses += 1
            pile = make_pile(self.cfg, n_targets, target_type, seed)
            self._save(pile)
        else:
            self.pile_hits += 1
        self._piles[key] = pile
        while len(self._piles) > self.max_piles:
            self._piles.popitem(last=False)
        return pile

    def cached_pile(self, seed: int, target_type: str, n_targets: int) -> Pile | None:
        """The pile for (seed, target type, count) if a cache holds it, else None (never simulates).
        A file written before a health check existed is judged on load, as by :meth:`pile`."""
        key = self.cfg.pile_key(n_targets, target_type, seed)
        return self._piles.get(key) or self._load(key)

    def judge_cached(self, piles):
        """Judge piles again as the on-disk cache holds them now (:meth:`cached_pile`; nothing is
        simulated).  ``piles``: iterable of ``(target_type, n_targets, seed)``.  Returns
        ``(flagged, unknown)``: the sets of those flagged now and of those the cache does not
        hold, or None when this world has no disk cache."""
        if self.cache_dir is None:
            return None
        flagged, unknown = set(), set()
        for tt, nt, seed in piles:
            pile = self.cached_pile(int(seed), tt, int(nt))
            if pile is None:
                unknown.add((tt, nt, seed))
            elif not pile.health.ok:
                flagged.add((tt, nt, seed))
        return flagged, unknown

    def _path(self, key: str) -> Path | None:
        return self.cache_dir / f"pile-{key}.npz" if self.cache_dir else None

    def _save(self, pile: Pile):
        path = self._path(pile.key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        phases = [{k: v for k, v in ph.to_dict().items() if k != "ok"} for ph in pile.health.phases]
        np.savez(tmp, qpos=pile.qpos, meta=np.array([pile.n_targets, pile.seed, pile.top, pile.height,
                                                     pile.sim_time, pile.wall_time]),
                 target_type=np.array(pile.target_type), health_ok=np.array(pile.health.ok),
                 health=np.array(json.dumps(phases, default=lambda o: o.item() if hasattr(o, "item") else str(o))))
        os.replace(tmp, path)

    def _load(self, key: str) -> Pile | None:
        path = self._path(key)
        if path is None or not path.exists():
            return None
        try:
            z = np.load(path)
            n, seed, top, height, sim, wall = z["meta"]
            if "health" in z:  # the pile's own per-phase report
                phases = json.loads(str(z["health"]))
                for ph in phases:  # written before the geometric reading (session 17): not measured
                    ph.setdefault("geometric_penetration_ratio", float("nan"))
                health = HealthReport([PhaseHealth(**ph) for ph in phases])
                if phases and any("targets_in_wall" not in ph for ph in phases):
                    # written before strands were checked for the wall (session 14): judge the
                    # pile's final state, i.e. the end of its last phase, now
                    health.phases[-1].targets_in_wall = self._targets_in_wall(int(n), str(z["target_type"]), z["qpos"])
            elif bool(z["health_ok"]):  # files written before the report was stored
                health = HealthReport([PhaseHealth("cached-pile")])
            else:
                health = HealthReport([PhaseHealth("cached-pile", warnings={"unhealthy (details not stored)": 1})])
            return Pile(int(n), str(z["target_type"]), int(seed), z["qpos"], float(top), float(height), health,
                        float(sim), float(wall), key)
        except Exception:  # a corrupt cache file is regenerated, never trusted
            return None

    def _targets_in_wall(self, n_targets: int, target_type: str, qpos: np.ndarray) -> int:
        scene = build_scene(self.cfg, (), n_targets, target_type)
        data = mujoco.MjData(scene.model)
        data.qpos[: qpos.size] = qpos
        mujoco.mj_kinematics(scene.model, data)
        return HealthMonitor(scene).targets_in_wall(data)

    # ------------------------------------------------------------------ picks
    def scene(self, pile: Pile, params: PickParams) -> Scene:
        key = (pile.n_targets, pile.target_type, params.grain, params.grain_count)
        if key in self._scenes:
            self._scenes.move_to_end(key)
            return self._scenes[key]
        sc = pick_scene(self.cfg, pile, params)
        self._scenes[key] = sc
        while len(self._scenes) > self.max_scenes:
            self._scenes.popitem(last=False)
        return sc

    def pick(self, pile: Pile, params: PickParams, seed: int, observer=None) -> PickResult:
        """One pick on ``pile`` (see :func:`tangle_gym.world.protocol.pick`)."""
        return pick(self.cfg, pile, params, seed, scene=self.scene(pile, params), observer=observer)

    def build(self, grain_specs=(), n_targets: int = 0, target_type="non-spiky", magnet=False) -> Scene:
        """A bare scene (experiments, renderers)."""
        return build_scene(self.cfg, grain_specs, n_targets, target_type, magnet)

"""Floor 2 of tangle-gym: the MuJoCo world (scene building, protocol, caches, health, config).

The envs and experiments use only what this package exports.
"""
from .config import (PRESETS, ContainerConfig, HealthConfig, MagnetConfig, ProtocolConfig, SolverConfig,
                     TargetConfig, WorldConfig, default_config)
from .health import HealthMonitor, HealthReport, PhaseHealth
from .protocol import (DROP_HEIGHT_RANGE, DWELL_RANGE, ENERGISE_DELAY_RANGE, GRAIN_COUNT_RANGE, PickParams,
                       PickResult, Pile, grain_polylines, magnet_force, make_pile, pick, picked_targets,
                       place_targets, remaining_pile)
from .scene import CAMERAS, OFFSCREEN, TARGET_TYPES, Scene, build_scene
from .world import World

__all__ = [
    "PRESETS", "ContainerConfig", "HealthConfig", "MagnetConfig", "ProtocolConfig", "SolverConfig",
    "TargetConfig", "WorldConfig", "default_config", "HealthMonitor", "HealthReport", "PhaseHealth",
    "DROP_HEIGHT_RANGE", "DWELL_RANGE", "ENERGISE_DELAY_RANGE", "GRAIN_COUNT_RANGE", "PickParams", "PickResult",
    "Pile", "grain_polylines", "magnet_force", "make_pile", "pick", "picked_targets", "place_targets",
    "remaining_pile", "CAMERAS", "OFFSCREEN", "TARGET_TYPES", "Scene", "build_scene", "World",
]

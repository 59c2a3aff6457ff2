"""The scripted picker: the paper's fixed procedure (section 2.2.1).

Type-4 steel grains, N_g = 100, a fixed drop height, the magnet energised on
full contact and lifted after a short dwell.  Same interface as a
stable-baselines3 model, so every evaluation treats them alike.
"""
from __future__ import annotations

import copy

import numpy as np

__all__ = ["ScriptedPicker", "RandomPolicy"]


class ScriptedPicker:
    """``predict(obs, deterministic=True) -> (action, None)``, in native [-1, 1] units.

    Args:
        env: the env (or its ``unwrapped``) whose ``encode_action`` maps the
            physical parameters; the values are clipped into the env's ranges.
        grain_type, grain_count, drop_height (m), energise_delay (s), dwell (s):
            the fixed procedure.
    """

    def __init__(self, env, grain_type: int = 4, grain_count: int = 100, drop_height: float = 0.10,
                 energise_delay: float = 0.0, dwell: float = 0.1):
        u = getattr(env, "unwrapped", env)
        clip = lambda v, r: float(np.clip(v, r[0], r[1]))  # noqa: E731
        self.params = dict(
            drop_height=clip(drop_height, u.drop_height_range),
            grain_type=int(min(grain_type, u.max_grain_type)),
            grain_count=int(clip(grain_count, u.grain_count_range)),
            energise_delay=clip(energise_delay, u.energise_delay_range),
            dwell=clip(dwell, u.dwell_range),
        )
        self._action = u.encode_action(**self.params)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(obs)
        if obs.ndim == 2:  # vectorised envs
            return np.repeat(self._action[None], len(obs), axis=0), state
        return self._action.copy(), state


class RandomPolicy:
    """Uniform random actions from the env's action space, seeded.  The policy samples from its
    own copy of the space, so it neither reseeds the env's space nor shares its stream with
    another policy on the same env."""

    def __init__(self, env, seed: int = 0):
        self.space = copy.deepcopy(env.action_space)
        self.space.seed(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = False):
        obs = np.asarray(obs)
        if obs.ndim == 2:
            return np.stack([self.space.sample() for _ in range(len(obs))]), state
        return self.space.sample(), state

"""TangleBinPick-v0: repeated picks from one bin."""
from __future__ import annotations

from gymnasium.utils import EzPickle

from ..world import remaining_pile
from .base import PickEnvBase

__all__ = ["TangleBinPickEnv"]


class TangleBinPickEnv(PickEnvBase, EzPickle):
    """Repeated picks from the same bin; the pile persists between steps.

    Action, starting state, rendering and arguments as :class:`TanglePickEnv`,
    plus ``max_picks`` (step budget, default 5).

    ## Observation
    As TanglePick-v0 (n_targets is the number left in the bin), followed by
    ``[picks_done / max_picks, targets_left / targets_at_start]``.

    ## Dynamics
    After each pick the picked targets leave; the rest stay as they fell
    (their velocities are dropped); grains are not left in the bin.

    ## Rewards
    Targets picked by this step's pick.

    ## Episode end
    ``terminated`` when the bin is empty; ``truncated`` after ``max_picks``
    steps.

    ## Info
    As TanglePick-v0, plus ``targets_left`` and ``picks_done``.  The pile of a later pick is the
    one the earlier picks left, so its health (``info["health"]["pile"]``, and ``health_ok``)
    carries theirs: one unhealthy pick marks the rest of the episode unhealthy.
    """

    def __init__(self, max_picks: int = 5, **kwargs):
        if int(max_picks) != max_picks or max_picks < 1:
            raise ValueError(f"max_picks must be a positive integer, got {max_picks!r}")
        self.max_picks = int(max_picks)
        EzPickle.__init__(self, max_picks=max_picks, **kwargs)
        PickEnvBase.__init__(self, **kwargs)

    def _extra_obs_size(self):
        return 2

    def _extra_obs(self):
        left = self._pile.n_targets if self._pile is not None else 0
        return [self._picks / self.max_picks, left / max(self._n0, 1)]

    _picks = 0
    _n0 = 1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._draw_pile()
        self._n0 = self._pile.n_targets
        self._picks = 0
        self._last = None
        self._needs_reset = False
        return self._observation(), {"n_targets": self._n0, "target_type": self._pile.target_type,
                                     "pile_seed": self._pile.seed, "pile_health_ok": self._pile.health.ok}

    def step(self, action):
        res, info = self._pick(action)
        self._picks += 1
        rest = remaining_pile(self.world.cfg, self._pile, res)
        if rest is not None:  # the bin as this pick left it: its health is the pile's and every pick's since
            rest.health = self._pile.health.extend(res.health)
        self._set_pile(rest)
        terminated = rest is None
        truncated = not terminated and self._picks >= self.max_picks
        info["targets_left"] = 0 if rest is None else rest.n_targets
        info["picks_done"] = self._picks
        obs = self._observation()
        if terminated or truncated:
            self._needs_reset = True
        return obs, float(res.n_picked), terminated, truncated, info

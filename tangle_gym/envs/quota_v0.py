"""TanglePickQuota-v0: pick as close as possible to a requested number of targets."""
from __future__ import annotations

from gymnasium.utils import EzPickle

from .base import PickEnvBase

__all__ = ["TanglePickQuotaEnv"]


class TanglePickQuotaEnv(PickEnvBase, EzPickle):
    """Food portioning: pick a requested number of targets (the paper notes that
    vacuum alone cannot control the quantity picked).

    Action, starting state, rendering and arguments as :class:`TanglePickEnv`,
    plus ``quota_range`` (default (1, 15)): the requested count is drawn
    uniformly from it at reset, capped at the pile's target count.

    ## Observation
    As TanglePick-v0, followed by ``[quota / 400]``.

    ## Rewards
    ``-|picked - quota|``.

    ## Episode end
    Terminates after the single step.

    ## Info
    As TanglePick-v0 (``picked`` is still the picked count), plus ``quota``
    and ``miss`` (picked - quota).
    """

    def __init__(self, quota_range=(1, 15), **kwargs):
        a, b = quota_range
        if int(a) != a or int(b) != b or not 1 <= a <= b <= 400:
            raise ValueError(f"quota_range must be integers 1 <= low <= high <= 400, got {quota_range!r}")
        self.quota_range = (int(a), int(b))
        EzPickle.__init__(self, quota_range=quota_range, **kwargs)
        PickEnvBase.__init__(self, **kwargs)

    quota = 0

    def _extra_obs_size(self):
        return 1

    def _extra_obs(self):
        return [self.quota / 400.0]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._draw_pile()
        hi = min(self.quota_range[1], self._pile.n_targets)
        lo = min(self.quota_range[0], hi)
        self.quota = int(self.np_random.integers(lo, hi + 1))
        self._last = None
        self._needs_reset = False
        return self._observation(), {"n_targets": self._pile.n_targets, "target_type": self._pile.target_type,
                                     "pile_seed": self._pile.seed, "quota": self.quota,
                                     "pile_health_ok": self._pile.health.ok}

    def step(self, action):
        res, info = self._pick(action)
        self._needs_reset = True
        info["quota"] = self.quota
        info["miss"] = res.n_picked - self.quota
        return self._observation(), -float(abs(res.n_picked - self.quota)), True, False, info

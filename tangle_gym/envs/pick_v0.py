"""TanglePick-v0: one entangled pick per episode."""
from __future__ import annotations

from gymnasium.utils import EzPickle

from .base import PickEnvBase

__all__ = ["TanglePickEnv"]


class TanglePickEnv(PickEnvBase, EzPickle):
    """One pick per episode: drop ferromagnetic grains on a settled pile of
    flexible targets, magnetise them, lift, and count the targets that come along.

    ## Action space
    ``Box(-1, 1, (5,), float32)``, decoded linearly (see :meth:`decode_action`,
    :meth:`encode_action`) to, in order:

    ==  ==============  =========================================  =============
    #   name            meaning                                    default range
    ==  ==============  =========================================  =============
    0   drop_height     release height of the grains' lowest       [0, 0.2] m
                        point above the pile top
    1   grain_type      number of corners N_c (rounded)            0 .. 4
    2   grain_count     grains dropped N_g (rounded)               1 .. 200
    3   energise_delay  magnet switched on this long after full    [-0.2, 0.5] s
                        contact (negative: during the approach)
    4   dwell           energised magnet rests on the pile this    [0, 0.5] s
                        long before lifting
    ==  ==============  =========================================  =============

    Components outside [-1, 1] are clipped (``info["action_clipped"]``);
    NaN/inf or a wrong shape raise ``ValueError``.

    ## Observation space
    ``Box(float32)``: ``[is_non_spiky, is_spiky, n_targets / 400, pile_top_m]``
    followed, when ``height_map_size = k > 0``, by a k x k map (m) of the
    highest target link over the container: what a robot knows before picking.

    ## Rewards
    The number of targets picked (lifted clear of the pile and the container
    at the end of the hold: every link centre 5 mm above the rim, touching nothing of the pile;
    see :func:`tangle_gym.world.picked_targets` and ``ProtocolConfig.pick_rule``).

    ## Starting state
    A settled pile (pour, shake, settle) drawn from ``pile_pool`` seeds per
    (target type, count), target type per ``target_type`` (``"mix"`` draws
    one per episode) and count uniformly in ``n_targets_range``.  Piles are
    cached, so the pick itself is all that a step simulates.

    ## Episode end
    Terminates after the single step (``terminated=True``); never truncated.

    ## Info
    ``picked``, ``picking_ratio``, ``n_targets``, ``target_type``,
    ``grains_used``, ``grains_lifted``, ``grains_lost``, ``action`` (decoded,
    physical units), ``action_clipped``, ``sim_time`` (s, simulated), ``wall_time`` (s; only
    with ``report_wall_time=True``, since it breaks Gymnasium's exact
    determinism checks; always in ``env.unwrapped.last_wall_time``), ``health_ok`` and ``health`` (per-phase numerical
    health of the pick and the pile; a phase where MuJoCo reset a diverged state is ``stopped`` and the later ones
    ``skipped``, and that pick's counts and reward are of the reset state, not physics), ``pile_seed``, ``picked_mask``, ``left_behind`` (targets
    frozen, each with a link below the rim, once the lifted cluster had left them, see
    ``ProtocolConfig.freeze_left_behind``; never picked), ``on_pile`` (targets whose links are all
    above the rim but that still touch the pile at the end, lifted or not: left out of ``picked`` by
    the presets' ``ProtocolConfig.pick_rule="clear"``, counted by the old ``"rim"`` rule: strands
    lying on a pile heaped above the rim, and lifted ones still touching strands that rest on the
    pile, see :func:`tangle_gym.world.protocol.on_pile`).

    ## Arguments
    ``target_type`` ("non-spiky", "spiky", "mix"), ``n_targets_range``,
    ``preset`` ("fast", "default", "reference" or a WorldConfig: every physical
    constant), ``grain_material`` ("steel", "acrylic", "wood"; only
    ferromagnetic grains are pulled), ``max_grain_type``, ``grain_count_range``,
    ``drop_height_range``, ``energise_delay_range``, ``dwell_range``,
    ``segment_length``, ``segment_thickness`` (m), ``pile_pool``,
    ``height_map_size``, ``cache_dir`` (on-disk pile cache), ``report_wall_time``, ``render_mode``
    ("rgb_array", "depth_array"), ``width``, ``height`` (pixels, at most 640 x 480), ``camera``
    ("side", "top").
    """

    def __init__(self, **kwargs):
        EzPickle.__init__(self, **kwargs)
        PickEnvBase.__init__(self, **kwargs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._draw_pile()
        self._last = None
        self._needs_reset = False
        return self._observation(), {"n_targets": self._pile.n_targets, "target_type": self._pile.target_type,
                                     "pile_seed": self._pile.seed, "pile_health_ok": self._pile.health.ok}

    def step(self, action):
        res, info = self._pick(action)
        self._needs_reset = True
        return self._observation(), float(res.n_picked), True, False, info

"""The hard cases every preset must survive (tests and ``benchmarks/stress.py`` share them).

Each case is a pile (target type, count) and a pick at the edge of the allowed ranges:
the highest drop, the strongest magnet, one grain straight onto a single strand, and the
largest grain and target counts.  :func:`run_hard_case` returns the pile and the pick
result; their health reports say whether anything went wrong.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..geometry import GrainSpec
from .config import MAX_MAGNET_STRENGTH
from .protocol import DROP_HEIGHT_RANGE, GRAIN_COUNT_RANGE, Pile, PickParams, PickResult
from .world import World

__all__ = ["HardCase", "HARD_CASES", "run_hard_case"]


@dataclass(frozen=True)
class HardCase:
    name: str
    target_type: str
    n_targets: int
    grain_count: int
    drop_height: float = 0.1
    magnet_strength: float | None = None
    grain_type: int = 4


HARD_CASES = (
    HardCase("max drop height", "spiky", 30, 50, drop_height=DROP_HEIGHT_RANGE[1]),
    HardCase("strongest magnet", "non-spiky", 30, 50, magnet_strength=MAX_MAGNET_STRENGTH),
    HardCase("single strand", "non-spiky", 1, 1, drop_height=DROP_HEIGHT_RANGE[1]),
    HardCase("max counts", "spiky", 200, GRAIN_COUNT_RANGE[1], drop_height=DROP_HEIGHT_RANGE[1]),
)


def run_hard_case(world: World, case: HardCase, seed: int = 0) -> tuple[Pile, PickResult]:
    pile = world.pile(seed, case.target_type, case.n_targets)
    params = PickParams(GrainSpec(case.grain_type), grain_count=case.grain_count, drop_height=case.drop_height,
                        magnet_strength=case.magnet_strength)
    return pile, world.pick(pile, params, seed=seed)

"""Throughput: env steps per second, one process against gym.make_vec(..., "async") with 1 and 2 workers.

Run: python benchmarks/throughput.py [--env TanglePick-v0] [--steps 12] [--repeats 3] [--preset fast]
                                     [--targets 30] [--grains 50]

Every env step is one pick (TanglePick-v0 episodes are one step long).  Piles are drawn from a
pool of ``--pile-pool`` seeds and warmed before timing in every process, so the figures are
the cost of picks, not of making piles.  Prints the median over repeats of steps per second
and the ratio to the single process measured in the same run.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

import tangle_gym  # noqa: F401


def _action(kw, env_id, n):
    from baselines.scripted import ScriptedPicker

    probe = gym.make(env_id, **kw)  # encode_action lives on a single env
    a = ScriptedPicker(probe, grain_count=n).predict(np.zeros(1))[0]
    probe.close()
    return a


def single(args, kw) -> float:
    env = gym.make(args.env, **kw)
    a = _action(kw, args.env, args.grains)
    for s in range(args.pile_pool):  # warm the pile cache
        env.reset(seed=s)
    t = time.perf_counter()
    for k in range(args.steps):
        env.reset(seed=k)
        env.step(a)
    env.close()
    return args.steps / (time.perf_counter() - t)


def vector(args, kw, workers: int) -> float:
    # SAME_STEP: every step picks.  Gymnasium's default (NEXT_STEP) spends the step after each
    # one-step episode on a reset that ignores the action, which would double the count.
    envs = gym.make_vec(args.env, num_envs=workers, vectorization_mode="async",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}, **kw)
    a = np.repeat(_action(kw, args.env, args.grains)[None], workers, axis=0)
    envs.reset(seed=list(range(workers)))
    for _ in range(max(args.pile_pool // workers, 1)):  # warm each worker's pile cache
        envs.step(a)
    n = max(args.steps // workers, 1)
    t = time.perf_counter()
    for _ in range(n):
        envs.step(a)  # one-step episodes: each step picks and resets in the same call
    envs.close()
    return n * workers / (time.perf_counter() - t)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="TanglePick-v0")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--targets", type=int, default=30)
    ap.add_argument("--grains", type=int, default=50)
    ap.add_argument("--target-type", default="spiky")
    ap.add_argument("--pile-pool", type=int, default=2)
    a = ap.parse_args(argv)
    kw = dict(preset=a.preset, n_targets_range=(a.targets, a.targets), target_type=a.target_type,
              pile_pool=a.pile_pool)
    res = {"1 process": [], "async, 1 worker": [], "async, 2 workers": []}
    for _ in range(a.repeats):  # interleaved, so that drifts in machine load hit every mode alike
        res["1 process"].append(single(a, kw))
        res["async, 1 worker"].append(vector(a, kw, 1))
        res["async, 2 workers"].append(vector(a, kw, 2))
    print(f"command: python benchmarks/throughput.py {' '.join(sys.argv[1:])}")
    print(f"{a.env}, preset {a.preset}, {a.targets} {a.target_type} targets, {a.grains} grains; "
          f"{os.cpu_count()} CPUs; median of {a.repeats}")
    base = statistics.median(res["1 process"])
    print(f"{'mode':>18} {'steps/s':>8} {'s/1000 steps':>12} {'x 1 process':>11}")
    for k, v in res.items():
        m = statistics.median(v)
        print(f"{k:>18} {m:>8.3f} {1000 / m:>12.0f} {m / base:>11.2f}")


if __name__ == "__main__":
    main()

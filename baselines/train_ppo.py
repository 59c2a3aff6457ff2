"""Train PPO (stable-baselines3) on a picking env, CleanRL style: read it top to bottom.

    python -m baselines.train_ppo --env-id TanglePick-v0 --total-timesteps 2000 --n-envs 2 --out runs/ppo

Uses the `fast` preset and cached piles; evaluates against the scripted picker on fixed seeds
every ``eval_every`` timesteps; saves checkpoints and the final model (``<out>/model.zip``).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Args:
    env_id: str = "TanglePick-v0"
    env_kwargs: dict = field(default_factory=lambda: {"preset": "fast", "n_targets_range": [50, 50]})
    total_timesteps: int = 2000
    n_envs: int = 2
    n_steps: int = 64          # per env per rollout
    batch_size: int = 64
    learning_rate: float = 3e-4
    seed: int = 0
    eval_every: int = 500      # timesteps; 0 disables
    eval_episodes: int = 5
    out: str = "runs/ppo"
    progress_bar: bool = False
    tensorboard: bool = False
    vec: str = "subproc"       # or "dummy"


def parse() -> Args:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, bool):
            ap.add_argument(f"--{f.name.replace('_', '-')}", action="store_true", default=default)
        elif isinstance(default, dict):
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=json.loads, default=default)
        else:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(default), default=default)
    return Args(**vars(ap.parse_args()))


def train(args: Args):
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, CallbackList
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import tangle_gym  # noqa: F401

    from .evaluate import evaluate
    from .scripted import ScriptedPicker

    # 1. seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 2. vectorised envs with Monitor
    vec_cls = SubprocVecEnv if args.vec == "subproc" and args.n_envs > 1 else DummyVecEnv
    envs = make_vec_env(args.env_id, n_envs=args.n_envs, seed=args.seed, env_kwargs=args.env_kwargs,
                        vec_env_cls=vec_cls, monitor_dir=str(out / "monitor"))

    # 3. the scripted picker's score on the fixed evaluation seeds, once
    probe = gym.make(args.env_id, **args.env_kwargs)
    eval_seeds = 10_000
    history = []
    if args.eval_every:
        scripted = evaluate(args.env_id, ScriptedPicker(probe), args.eval_episodes, eval_seeds, args.env_kwargs)
        history.append({"timesteps": 0, "policy": "scripted", **scripted["summary"]["return"]})

    class EvalAgainstScripted(BaseCallback):
        def _on_step(self) -> bool:
            if args.eval_every and self.num_timesteps % args.eval_every < args.n_envs:
                r = evaluate(args.env_id, self.model, args.eval_episodes, eval_seeds, args.env_kwargs)
                history.append({"timesteps": self.num_timesteps, "policy": "ppo", **r["summary"]["return"]})
                (out / "eval.json").write_text(json.dumps(history, indent=2))
            return True

    # 4. PPO
    model = PPO("MlpPolicy", envs, n_steps=args.n_steps, batch_size=args.batch_size,
                learning_rate=args.learning_rate, seed=args.seed, device="cpu", verbose=0,
                tensorboard_log=str(out / "tb") if args.tensorboard else None)
    callbacks = CallbackList([
        CheckpointCallback(save_freq=max(args.eval_every // args.n_envs, 1) if args.eval_every else 10**9,
                           save_path=str(out / "checkpoints")),
        EvalAgainstScripted(),
    ])
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.total_timesteps, callback=callbacks, progress_bar=args.progress_bar)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    (out / "eval.json").write_text(json.dumps(history, indent=2))
    summary = {"timesteps": model.num_timesteps, "wall_s": wall,
               "wall_s_per_1000_steps": 1000 * wall / max(model.num_timesteps, 1), "args": dataclasses.asdict(args)}
    (out / "train.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items() if k != "args"}))
    envs.close()
    probe.close()
    return model, summary


if __name__ == "__main__":
    train(parse())

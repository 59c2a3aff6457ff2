"""Train PPO (stable-baselines3) on a picking env, CleanRL style: read it top to bottom.

    python -m baselines.train_ppo --env-id TanglePick-v0 --total-timesteps 2000 --n-envs 2 --out runs/ppo

Uses the `fast` preset and cached piles; evaluates against the scripted picker on fixed seeds
every ``eval_every`` timesteps; saves checkpoints, the final model (``<out>/model.zip``), the
evaluation history (``eval.json``), the wall time (``train.json``), SB3's training log
(``sb3_log/progress.csv``, and TensorBoard events there with ``--tensorboard``) and the learning
curve (``learning_curve.png``: training episode returns from the Monitor logs, their moving mean,
the deterministic evaluations, and the scripted picker on the same evaluation seeds).

    python -m baselines.train_ppo --plot-only --out runs/ppo    # redraw the curve of a run
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import random
import textwrap
import time
import warnings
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
    n_epochs: int = 10         # PPO passes over each rollout
    seed: int = 0
    eval_every: int = 500      # timesteps; 0 disables
    eval_episodes: int = 5
    out: str = "runs/ppo"
    progress_bar: bool = False
    tensorboard: bool = False
    vec: str = "subproc"       # or "dummy"
    plot_only: bool = False    # only redraw <out>/learning_curve.png from a finished run
    normalize_obs: bool = False  # VecNormalize the observations (running mean/std; saved as obs_norm.npz)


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
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    import tangle_gym  # noqa: F401

    from .evaluate import ObsNormalizedPolicy, evaluate
    from .scripted import ScriptedPicker

    # 1. seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 2. vectorised envs with Monitor
    vec_cls = SubprocVecEnv if args.vec == "subproc" and args.n_envs > 1 else DummyVecEnv
    # "tangle_gym:<id>" makes each worker import tangle_gym (registering the ids) before gym.make:
    # SubprocVecEnv starts its workers by forkserver, which does not inherit our registrations
    vec_id = args.env_id if ":" in args.env_id else f"tangle_gym:{args.env_id}"
    envs = make_vec_env(vec_id, n_envs=args.n_envs, seed=args.seed, env_kwargs=args.env_kwargs,
                        vec_env_cls=vec_cls, monitor_dir=str(out / "monitor"))
    if args.normalize_obs:  # the envs' features span very different scales (e.g. quota / 400)
        envs = VecNormalize(envs, norm_obs=True, norm_reward=False)

    def policy_now():  # what evaluation runs: the model, seeing observations as in training
        if not args.normalize_obs:
            return model
        return ObsNormalizedPolicy(model, envs.obs_rms.mean, envs.obs_rms.var, envs.clip_obs, envs.epsilon)

    # 3. the scripted picker's score on the fixed evaluation seeds, once
    probe = gym.make(args.env_id, **args.env_kwargs)
    eval_seeds = 10_000
    history = []
    if args.eval_every:
        scripted = evaluate(args.env_id, ScriptedPicker(probe), args.eval_episodes, eval_seeds, args.env_kwargs)
        history.append({"timesteps": 0, "policy": "scripted", **scripted["summary"]["return"]})

    class EvalAgainstScripted(BaseCallback):
        def _on_training_start(self) -> None:  # the untrained policy: the curve's first point
            if args.eval_every:
                r = evaluate(args.env_id, policy_now(), args.eval_episodes, eval_seeds, args.env_kwargs)
                history.append({"timesteps": 0, "policy": "ppo", **r["summary"]["return"]})

        def _on_step(self) -> bool:
            if args.eval_every and self.num_timesteps % args.eval_every < args.n_envs:
                r = evaluate(args.env_id, policy_now(), args.eval_episodes, eval_seeds, args.env_kwargs)
                history.append({"timesteps": self.num_timesteps, "policy": "ppo", **r["summary"]["return"]})
                (out / "eval.json").write_text(json.dumps(history, indent=2))
            return True

    # 4. PPO
    model = PPO("MlpPolicy", envs, n_steps=args.n_steps, batch_size=args.batch_size,
                learning_rate=args.learning_rate, n_epochs=args.n_epochs, seed=args.seed, device="cpu", verbose=0)
    # SB3's own log (losses, KL, clip fraction) in the run folder; left to itself, SB3 makes an
    # empty /tmp/SB3-<date> folder for every run
    model.set_logger(configure(str(out / "sb3_log"), ["csv"] + (["tensorboard"] if args.tensorboard else [])))
    callbacks = CallbackList([
        CheckpointCallback(save_freq=max(args.eval_every // args.n_envs, 1) if args.eval_every else 10**9,
                           save_path=str(out / "checkpoints")),
        EvalAgainstScripted(),
    ])
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # SB3's progress bar is tqdm's rich one, which warns "rich is experimental/alpha" on every
        # run (tqdm.TqdmExperimentalWarning): noise to a user who asked for a bar
        warnings.filterwarnings("ignore", message="rich is experimental")
        model.learn(total_timesteps=args.total_timesteps, callback=callbacks, progress_bar=args.progress_bar)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if args.normalize_obs:  # evaluate.load_policy finds it beside the model
        policy_now().save(out / "obs_norm.npz")
    (out / "eval.json").write_text(json.dumps(history, indent=2))
    summary = {"timesteps": model.num_timesteps, "wall_s": wall,
               "wall_s_per_1000_steps": 1000 * wall / max(model.num_timesteps, 1), "args": dataclasses.asdict(args)}
    (out / "train.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items() if k != "args"}))
    envs.close()
    probe.close()
    model.logger.close()  # flush and close SB3's progress.csv (and TensorBoard events)
    plot_learning_curve(out)
    return model, summary


def monitor_returns(out: Path) -> np.ndarray:
    """(n, 2) array of (episodes so far, episode return) from the Monitor CSVs, in time order.
    (SB3's ``monitor.load_results`` does this but needs pandas, which SB3 2.9 no longer installs.)"""
    rows = []
    for f in sorted((Path(out) / "monitor").glob("*.monitor.csv")):
        lines = f.read_text().splitlines()[2:]  # a JSON comment line, then the header
        rows += [(float(t), float(r)) for r, _, t in (ln.split(",")[:3] for ln in lines if ln)]
    rows.sort()
    return np.array([(i + 1, r) for i, (_, r) in enumerate(rows)], float).reshape(-1, 2)


def plot_learning_curve(out, path=None, window: int = 64):
    """Draw ``<out>/learning_curve.png``; returns its path, or None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    out = Path(out)
    path = Path(path or out / "learning_curve.png")
    train_ret = monitor_returns(out)
    hist = json.loads((out / "eval.json").read_text()) if (out / "eval.json").exists() else []
    cfg = json.loads((out / "train.json").read_text())["args"] if (out / "train.json").exists() else {}
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if len(train_ret):
        ax.plot(train_ret[:, 0], train_ret[:, 1], ".", color="0.75", ms=3, label="training episode")
        w = min(window, len(train_ret))
        mov = np.convolve(train_ret[:, 1], np.ones(w) / w, mode="valid")
        ax.plot(train_ret[w - 1:, 0], mov, color="C0", label=f"training, moving mean of {w}")
    ppo = [h for h in hist if h["policy"] == "ppo"]
    if ppo:
        ax.errorbar([h["timesteps"] for h in ppo], [h["mean"] for h in ppo], yerr=[h["std"] for h in ppo],
                    fmt="o-", color="C1", capsize=3, label="PPO, deterministic evaluation (mean, std)")
    for h in hist:
        if h["policy"] == "scripted":
            ax.axhline(h["mean"], color="C3", ls="--", label=f"scripted picker ({h['mean']:.2f})")
    ax.set_xlabel("environment steps (picks)")
    ax.set_ylabel("episode return")
    ax.set_title(textwrap.fill(f"PPO on {cfg.get('env_id', '?')} {cfg.get('env_kwargs', '')}", 100), fontsize=7)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


if __name__ == "__main__":
    a = parse()
    if a.plot_only:
        print(plot_learning_curve(a.out))
    else:
        train(a)

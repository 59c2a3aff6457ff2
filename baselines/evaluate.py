"""Evaluate policies on a registered env over fixed seeds and print / save a table.

    python -m baselines.evaluate --env TanglePick-v0 --policies scripted random --episodes 10 \
        --env-kwargs '{"n_targets_range": [50, 50]}' --out runs/eval.json

A policy is ``scripted``, ``random`` or a path to a saved stable-baselines3
PPO model (``.zip``).  Every policy sees the same seeds.

``--show-actions N`` also prints each policy's deterministic action, decoded, on the first
observation of seeds ``--seed`` to ``--seed`` + N - 1 (resets only, no pick), beside what the
reset drew (pile, target count, and the quota of ``TanglePickQuota-v0``): what a learned policy
chooses for which pile or quota.  ``--episodes 0`` skips the evaluation.
"""
from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import tangle_gym  # noqa: F401  (registers the envs)

from .scripted import RandomPolicy, ScriptedPicker

__all__ = ["load_policy", "evaluate", "main", "ObsNormalizedPolicy"]


class ObsNormalizedPolicy:
    """A model trained on VecNormalize'd observations, fed raw ones: normalises them with the
    training statistics (mean, var; clipped to +-clip) before ``model.predict``."""

    def __init__(self, model, mean, var, clip: float = 10.0, epsilon: float = 1e-8):
        self.model = model
        self.mean, self.var = np.array(mean, np.float64), np.array(var, np.float64)
        self.clip, self.epsilon = float(clip), float(epsilon)

    def normalize(self, obs):
        z = (np.asarray(obs, np.float64) - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(self.normalize(obs), state, episode_start, deterministic)

    def save(self, path):
        np.savez(path, mean=self.mean, var=self.var, clip=self.clip, epsilon=self.epsilon)

    @classmethod
    def load(cls, model, path):
        z = np.load(path)
        return cls(model, z["mean"], z["var"], float(z["clip"]), float(z["epsilon"]))


def load_policy(name: str, env, seed: int = 0):
    if name == "scripted":
        return ScriptedPicker(env)
    if name == "random":
        return RandomPolicy(env, seed)
    path = Path(name)
    if path.suffix == ".zip" or path.with_suffix(".zip").exists():
        from stable_baselines3 import PPO

        model = PPO.load(str(path), device="cpu")
        norm = path.with_suffix(".zip").with_name("obs_norm.npz")  # written by train_ppo --normalize-obs
        return ObsNormalizedPolicy.load(model, norm) if norm.exists() else model
    raise ValueError(f"unknown policy {name!r}: use 'scripted', 'random' or a saved PPO .zip")


def evaluate(env_id: str, policy, episodes: int, seed: int = 0, env_kwargs=None, deterministic=True) -> dict:
    """Run ``episodes`` episodes (seeds seed, seed+1, ...) and summarise.

    Returns a dict with per-episode rows and the mean/std of the return, the
    picked targets, the picking ratio and the wall time per episode (s); a row's ``on_pile``: the
    strands above the rim that the count left out because they still touched the pile (summed over steps).
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    rows = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            done, ret, picked, ratio, n, lying = False, 0.0, 0, [], 0, 0
            t0 = time.perf_counter()
            healthy = True
            while not done:
                action, _ = policy.predict(obs, deterministic=deterministic)
                obs, r, term, trunc, info = env.step(action)
                ret += r
                picked += info["picked"]
                lying += info["on_pile"]
                ratio.append(info["picking_ratio"])
                healthy &= info["health_ok"]
                n += 1
                done = term or trunc
            rows.append({"seed": seed + k, "return": ret, "picked": picked, "picking_ratio": float(np.mean(ratio)),
                         "steps": n, "wall_time": time.perf_counter() - t0, "health_ok": bool(healthy),
                         "on_pile": lying})
    finally:
        env.close()
    summary = {}
    for key in ("return", "picked", "picking_ratio", "wall_time"):
        v = np.array([r[key] for r in rows], float)
        summary[key] = {"mean": float(v.mean()), "std": float(v.std())}
    summary["healthy_episodes"] = int(sum(r["health_ok"] for r in rows))
    return {"env": env_id, "episodes": episodes, "seed": seed, "rows": rows, "summary": summary}


def policy_actions(env_id: str, policy, n: int, seed: int = 0, env_kwargs=None) -> list[dict]:
    """The policy's deterministic action, decoded (``decode_action``), on the first observation of
    seeds ``seed`` .. ``seed + n - 1``, with the scalar items of each reset's info; nothing is picked."""
    env = gym.make(env_id, **(env_kwargs or {}))
    rows = []
    try:
        for k in range(n):
            obs, info = env.reset(seed=seed + k)
            action, _ = policy.predict(obs, deterministic=True)
            drawn = {key: v for key, v in info.items() if isinstance(v, (int, float, str, bool, np.integer))}
            rows.append({"seed": seed + k, **drawn, **env.unwrapped.decode_action(action)})
    finally:
        env.close()
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="TanglePick-v0")
    ap.add_argument("--policies", nargs="+", default=["scripted", "random"])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict of env constructor arguments")
    ap.add_argument("--out", default=None, help="write results to this .json or .csv")
    ap.add_argument("--show-actions", type=int, default=0, metavar="N",
                    help="print each policy's decoded action on the first observation of N seeds")
    a = ap.parse_args(argv)
    if a.episodes < 0 or a.show_actions < 0 or not (a.episodes or a.show_actions):
        raise SystemExit("--episodes and --show-actions must be >= 0, and one of them positive")
    kwargs = json.loads(a.env_kwargs)
    probe = gym.make(a.env, **kwargs)
    results, actions = {}, {}
    for name in a.policies:
        pol = load_policy(name, probe.unwrapped, a.seed)
        if a.episodes:
            results[name] = evaluate(a.env, pol, a.episodes, a.seed, kwargs)
        if a.show_actions:
            actions[name] = policy_actions(a.env, pol, a.show_actions, a.seed, kwargs)
    probe.close()
    for name, rows in actions.items():
        print(f"{name}: deterministic action on the first observation of seeds {a.seed}..{a.seed + a.show_actions - 1}")
        keys = list(rows[0])
        print("  " + " ".join(f"{k:>14}" for k in keys))
        for r in rows:
            print("  " + " ".join(f"{r[k]:>14.3f}" if isinstance(r[k], float) else f"{str(r[k]):>14}" for k in keys))
    if not results:
        return actions
    print(f"{a.env}  episodes={a.episodes}  seeds {a.seed}..{a.seed + a.episodes - 1}  kwargs={kwargs}")
    print(f"{'policy':<24}{'return':>16}{'picked':>16}{'picking ratio':>18}{'wall s/ep':>12}{'healthy':>9}")
    for name, r in results.items():
        s = r["summary"]
        print(f"{name:<24}{s['return']['mean']:>9.2f} ± {s['return']['std']:<5.2f}{s['picked']['mean']:>9.2f} ± "
              f"{s['picked']['std']:<5.2f}{s['picking_ratio']['mean']:>11.3f} ± {s['picking_ratio']['std']:<5.3f}"
              f"{s['wall_time']['mean']:>10.2f}{s['healthy_episodes']:>6}/{a.episodes}")
    if "scripted" in results and len(results) > 1:  # paired: every policy saw the same seeds
        from tangle_gym.experiments.fitting import mean_ci

        ref = np.array([r["return"] for r in results["scripted"]["rows"]])
        print("return minus the scripted picker's on the same seed (mean, 95 % t interval; wins/ties/losses):")
        for name, r in results.items():
            if name != "scripted":
                d = np.array([x["return"] for x in r["rows"]]) - ref
                print(f"  {name:<22}{d.mean():+8.2f} +- {mean_ci(d):.2f}   {(d > 0).sum()}/{(d == 0).sum()}/{(d < 0).sum()}")
    if a.out:
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix == ".csv":
            with out.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=["policy", "seed", "return", "picked", "picking_ratio", "steps",
                                                  "wall_time", "health_ok", "on_pile"])
                w.writeheader()
                for name, r in results.items():
                    for row in r["rows"]:
                        w.writerow({"policy": name, **row})
        else:
            out.write_text(json.dumps(results, indent=2))
        print(f"wrote {out}")
    return results


if __name__ == "__main__":
    main()

"""The ``tangle-gym`` command.

    tangle-gym demo [--episodes 3] [--preset fast] [--targets 50] [--target-type mix] [--video pick.gif]
    tangle-gym evaluate ...      (see python -m baselines.evaluate --help)
    tangle-gym packing ...       (the paper's packing experiment; see --help)
    tangle-gym entanglement ...  (entangled corners and grains per grain type; see --help)
    tangle-gym escape ...        (hourglass escape rate per grain type; see --help)
    tangle-gym picking-grid ...  (the simulated picking grid, Fig. 3B; local or Ray; see --help)
"""
from __future__ import annotations

import argparse
import sys


def demo(argv):
    import os

    if "--video" in argv:
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede importing mujoco
    import gymnasium as gym

    import tangle_gym  # noqa: F401
    from baselines.scripted import ScriptedPicker

    ap = argparse.ArgumentParser(prog="tangle-gym demo", description="Scripted picker episodes on TanglePick-v0")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--preset", default="fast", choices=["fast", "default", "reference"])
    ap.add_argument("--targets", type=int, default=50)
    ap.add_argument("--target-type", default="mix", choices=["mix", "non-spiky", "spiky"])
    ap.add_argument("--grains", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--video", default=None, help="save the first episode's pick as an animated GIF here")
    a = ap.parse_args(argv)
    env = gym.make("TanglePick-v0", preset=a.preset, n_targets_range=(a.targets, a.targets), target_type=a.target_type,
                   report_wall_time=True, render_mode="rgb_array" if a.video else None)
    picker = ScriptedPicker(env, grain_count=a.grains)
    print(f"scripted picker: {picker.params}; preset={a.preset}")
    total = 0
    for k in range(a.episodes):
        obs, info0 = env.reset(seed=a.seed + k)
        action, _ = picker.predict(obs)
        if a.video and k == 0:
            env.unwrapped.record_next_pick(every=2)
        obs, reward, term, trunc, info = env.step(action)
        if a.video and k == 0:
            from tangle_gym.envs import save_video

            print(f"video of episode 0: {save_video(env.unwrapped.last_frames, a.video, fps=25)}")
        total += info["picked"]
        ids = [int(i) for i in info["picked_mask"].nonzero()[0]]
        health = "ok" if info["health_ok"] else "; ".join(info["health"]["pick"]["problems"] + info["health"]["pile"]["problems"])
        print(f"episode {k}: {info['target_type']:>9} pile of {info['n_targets']}: picked {info['picked']} "
              f"(ratio {info['picking_ratio']:.2f}) targets {ids}; grains lifted {info['grains_lifted']}/"
              f"{info['grains_used']}; sim {info['sim_time']:.2f} s, wall {info['wall_time']:.1f} s; health {health}")
    print(f"total picked over {a.episodes} episodes: {total}")
    env.close()
    return 0


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd == "demo":
        return demo(rest)
    if cmd == "picking-grid":
        from tangle_gym.experiments.picking_grid import main as grid

        return grid(rest)
    if cmd == "escape":
        from tangle_gym.experiments.escape import main as escape

        return escape(rest)
    if cmd == "entanglement":
        from tangle_gym.experiments.entanglement import main as entanglement

        return entanglement(rest)
    if cmd == "packing":
        from tangle_gym.experiments.packing import main as packing

        return packing(rest)
    if cmd == "evaluate":
        from baselines.evaluate import main as ev

        ev(rest)
        return 0
    print(f"unknown command {cmd!r}\n{__doc__}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

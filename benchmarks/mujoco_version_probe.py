"""What the installed MuJoCo does differently where tangle-gym is sensitive to it.

tangle-gym pins MuJoCo 4.0.1 (pyproject.toml): every preset, cached pile and figure is of 4.0.1,
and 4.1.0 flagged spiky piles unhealthy.  Run this script under each MuJoCo to compare (it
prints the installed version; nothing here is a pass/fail test):

1. **Capsule against box** (the strands' spikes against the container's wall boxes): the
   contact distance MuJoCo reports for random poses of a 1 mm capsule against a 4 mm thick
   wall box, against the exact signed distance of the capsule's segment to the box, binned by
   depth.  Where they part says where the collider stops being exact.
2. **Piles**: the health of settled piles (pour, shake, settle) of each target type, and the
   deepest contact of each phase as a fraction of the two geoms' combined half-thicknesses
   (the monitor's ``max_penetration_ratio``; the alarm is ``HealthConfig.max_penetration_ratio``)
   with the kinds of geoms that reached it (``benchmarks/pile_health.py``).

Usage (the second MuJoCo in a venv of its own, this checkout installed there with --no-deps)::

    python benchmarks/mujoco_version_probe.py --preset fast --targets 30 --seeds 6
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from pile_health import pile_table  # noqa: E402

#: the container wall's box half-sizes (m): 4 mm thick, one of the polygon's sides, 60 mm high,
#: and the spike's radius and half-length (m), as in the default config
WALL_HALF = np.array([0.002, 0.0072, 0.03])
SPIKE_RADIUS, SPIKE_HALF_LENGTH = 0.0005, 0.002


def exact_signed_distance(pos: np.ndarray, axis: np.ndarray, half: np.ndarray = WALL_HALF,
                          radius: float = SPIKE_RADIUS, half_length: float = SPIKE_HALF_LENGTH,
                          samples: int = 161) -> np.ndarray:
    """(N,) signed distance (m, negative inside) of capsules at ``pos`` (N, 3) along unit
    ``axis`` (N, 3) to the box of half-sizes ``half`` at the origin, sampled along the segment
    (exact to about half_length / samples)."""
    t = np.linspace(-half_length, half_length, samples)
    pts = pos[:, None, :] + t[None, :, None] * axis[:, None, :]
    q = np.abs(pts) - half
    box = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
    return box.min(axis=1) - radius


def capsule_box(n: int = 20000, seed: int = 0):
    """Contact distance MuJoCo reports and the exact one, for ``n`` random capsule poses around
    the wall box.  Returns (reported, exact), (n,) each, NaN where MuJoCo made no contact."""
    xml = f"""<mujoco><option gravity="0 0 0"/><worldbody>
    <geom type="box" size="{WALL_HALF[0]} {WALL_HALF[1]} {WALL_HALF[2]}"/>
    <body><freejoint/><geom type="capsule" size="{SPIKE_RADIUS} {SPIKE_HALF_LENGTH}"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    reach = SPIKE_RADIUS + SPIKE_HALF_LENGTH
    pos = rng.uniform(-1, 1, (n, 3)) * [WALL_HALF[0] + reach, WALL_HALF[1] + reach, 0.01]  # around the wall's middle
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    reported = np.full(n, np.nan)
    axis = np.zeros((n, 3))
    for i in range(n):
        d.qpos[:3], d.qpos[3:7] = pos[i], quat[i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        axis[i] = d.xmat[1].reshape(3, 3)[:, 2]  # the capsule's axis is its local z
        if d.ncon:
            reported[i] = d.contact.dist[: d.ncon].min()
    return reported, exact_signed_distance(pos, axis)


def _capsule_box_table(n: int):
    reported, exact = capsule_box(n)
    hit = np.isfinite(reported)
    print(f"\n1. capsule (r {SPIKE_RADIUS * 1e3:g} mm) against wall box ({2 * WALL_HALF[0] * 1e3:g} mm thick): "
          f"{hit.sum()} of {n} poses in contact")
    print("| exact depth (mm) | contacts | mean abs error (mm) | max abs error (mm) | deepest reported (mm) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    edges = [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 10.0]
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = hit & (-exact >= lo * 1e-3) & (-exact < hi * 1e-3)
        if s.any():
            err = np.abs(reported[s] - exact[s]) * 1e3
            print(f"| {lo:g} to {hi:g} | {s.sum()} | {err.mean():.4f} | {err.max():.3f} | {-reported[s].min() * 1e3:.3f} |")
    over = hit & (-reported > SPIKE_RADIUS + WALL_HALF[0])
    print(f"reported deeper than the combined half-thicknesses ({(SPIKE_RADIUS + WALL_HALF[0]) * 1e3:g} mm, "
          f"penetration ratio > 1): {over.sum()} contacts")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--targets", type=int, default=30)
    ap.add_argument("--seeds", type=int, default=6, help="piles per target type (0 skips the piles)")
    ap.add_argument("--poses", type=int, default=20000, help="capsule-box poses (0 skips them)")
    a = ap.parse_args(argv)
    print(f"MuJoCo {mujoco.__version__}")
    if a.poses:
        _capsule_box_table(a.poses)
    if a.seeds:
        print("\n2. piles")
        pile_table([a.preset], [a.targets], a.seeds, ["spiky", "non-spiky"])


if __name__ == "__main__":
    main()

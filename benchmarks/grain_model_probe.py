"""Probes of the granular discrepancies (hourglass escape, packing) for other grain models.

Run: python benchmarks/grain_model_probe.py [--type 4] [--ratio 2] [--time 10] [--presets fast "fast:solver.impratio=10.0"]
                                       [--models round beads square "round,friction=1.0"]
                                       [--amplitude 0.0005] [--seed 0] [--pour-tilts 35 90]
                                       [--funnel-length 0.5] [--solref 0.002] [--packing]
                                       [--pour-batch-drops 0.1]

The experiments (``python -m tangle_gym.experiments.escape`` and ``.packing``) always use round
acrylic grains; this script runs their scenes for other grain models: a cross-section
(``round``, ``square``, ``beads``) with optional friction coefficients (``beads,friction=1.0``,
``round,torsional=0.005,rolling=1e-4``: resistance to spinning and rolling, condim 6).

* default, the hourglass (20 g of grains, both chambers 5 d_g wide, funnel ``--ratio`` d_g,
  vertical vibration): per model the grains escaped in the first 0.5 s and in all, the R^2 of
  a linear N_eg(t) and the packing fraction in the upper chamber;
* ``--packing``: the packing experiment's cylinder (800 segments, 50 mm x 100 mm, vibrated for
  ``--time`` s): per model the packing fraction.

``--presets`` takes presets and variants of them (``bench_world.py``'s ``preset:section.field=value``
syntax, e.g. ``fast:solver.impratio=10.0`` or ``fast:solver.noslip_iterations=10``); every model
runs at every preset.  Wall seconds are printed too (models of one run share the machine's load,
so theirs compare).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_world import preset_config  # noqa: E402

from tangle_gym.experiments.escape import linear_r2  # noqa: E402
from tangle_gym.geometry import GrainSpec, packing_fraction, pile_height  # noqa: E402
from tangle_gym.world.granular import hourglass_escape, pour_and_vibrate  # noqa: E402


#: model options and the acrylic material's fields they set
OPTIONS = {"friction": "friction", "torsional": "torsional_friction", "rolling": "rolling_friction"}


def grain(model: str, n_corners: int) -> GrainSpec:
    """``cross_section[,friction=F][,torsional=T][,rolling=R]`` as an acrylic :class:`GrainSpec`
    (torsional and rolling friction in m, MuJoCo's condim-6 coefficients; see ``Material``)."""
    cs, *opts = model.split(",")
    spec = GrainSpec(n_corners, material="acrylic", cross_section=cs)
    for o in opts:
        name, _, value = o.partition("=")
        if name not in OPTIONS or not value:
            raise SystemExit(f"model options are friction=F, torsional=T, rolling=R; got {o!r} in {model!r}")
        spec = spec.with_(material=dataclasses.replace(spec.material, **{OPTIONS[name]: float(value)}))
    return spec


def _runs(a, cfgs):
    """(tilt, batch drop, config) of every run, printing a line where the preset changes."""
    for tilt in a.pour_tilts:
        for bd in a.pour_batch_drops:
            for name, cfg in cfgs.items():
                if len(cfgs) > 1:
                    print(f"--- preset {name}", flush=True)
                yield tilt, bd, cfg


def _packing(a, cfgs, specs) -> int:
    """The packing experiment's replica (``experiments/packing.py``) for each model and tilt."""
    print(f"{'model':>22} {'tilt':>4} {'batch':>5} {'grains':>6} {'fastest':>7} {'P.F.':>6} {'wall s':>7} healthy")
    for tilt, bd, cfg in _runs(a, cfgs):
        for model, spec in zip(a.models, specs):
            n = 800 // spec.n_segments
            t0 = time.perf_counter()
            r = pour_and_vibrate(cfg, [spec] * n, 0.05, 0.1, seed=a.seed, vibrate_time=a.time,
                                 amplitude=a.amplitude, pour_tilt_deg=tilt, pour_batch_drop=bd)
            pf = packing_fraction(n * spec.volume, 0.05, pile_height(r.com_z, floor_z=0.0))
            fastest = max(p.max_speed for p in r.health.phases if p.phase == "pour")
            print(f"{model:>22} {tilt:>4g} {'all' if bd is None else f'{bd:g}':>5} {n:>6} {fastest:>7.2f} "
                  f"{pf:>6.3f} {time.perf_counter() - t0:>7.0f} "
                  f"{'yes' if r.health.ok else '; '.join(r.health.problems)}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--type", type=int, default=4)
    ap.add_argument("--ratio", type=float, default=2.0, help="funnel diameter / grain diameter")
    ap.add_argument("--time", type=float, default=10.0, help="vibration time after opening (s)")
    ap.add_argument("--mass-g", type=float, default=20.0)
    ap.add_argument("--presets", nargs="+", default=["fast"],
                    help="presets or variants (preset:section.field=value,...); every model runs at each")
    ap.add_argument("--models", nargs="+", default=["round", "beads"])
    ap.add_argument("--amplitude", type=float, default=0.0005, help="vibration amplitude (m), 30 Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pour-tilts", nargs="+", type=float, default=[35.0],
                    help="pour the grains tilted up to this from the horizontal (degrees; 90: random); "
                         "every model runs at every tilt")
    ap.add_argument("--funnel-length", type=float, default=None, help="in grain diameters (default 0.5)")
    ap.add_argument("--solref", type=float, default=None,
                    help="contact time constant (s) instead of the preset's (softer contacts: larger)")
    ap.add_argument("--packing", action="store_true", help="the packing experiment's scene, not the hourglass")
    ap.add_argument("--pour-batch-drops", nargs="+", type=float, default=[None],
                    help="release the pour in batches so that no grain falls more than this (m); every model "
                         "runs at every value (default: all at once)")
    a = ap.parse_args(argv)
    cfgs = {name: preset_config(name) for name in a.presets}  # bad presets and models fail before anything runs
    if a.solref is not None:
        cfgs = {k: c.replace(solver=dataclasses.replace(c.solver, solref=(a.solref, c.solver.solref[1])))
                for k, c in cfgs.items()}
    specs = [grain(m, a.type) for m in a.models]
    print(f"command: python benchmarks/grain_model_probe.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    if a.packing:
        return _packing(a, cfgs, specs)
    print(f"{'model':>22} {'tilt':>4} {'grains':>6} {'by 0.5 s':>8} {'escaped':>7} {'R^2':>6} {'P.F.':>6} "
          f"{'wall s':>7} healthy")
    for tilt, bd, cfg in _runs(a, cfgs):
        for model, spec in zip(a.models, specs):
            n = max(1, int(round(a.mass_g / 1000 / spec.mass)))
            t0 = time.perf_counter()
            r = hourglass_escape(cfg, [spec] * n, 5 * spec.diameter, a.ratio * spec.diameter, seed=a.seed,
                                 vibrate_time=a.time, amplitude=a.amplitude, pour_tilt_deg=tilt, pour_batch_drop=bd,
                                 funnel_length=None if a.funnel_length is None else a.funnel_length * spec.diameter)
            wall = time.perf_counter() - t0
            early = int(r.n_escaped[np.searchsorted(r.t, 0.5 - 1e-9)]) if r.t[-1] >= 0.5 else int(r.n_escaped[-1])
            print(f"{model:>22} {tilt:>4g} {n:>6} {early:>8} {int(r.n_escaped[-1]):>7} "
                  f"{linear_r2(r.t, r.n_escaped):>6.3f} {r.packing_fraction:>6.3f} {wall:>7.0f} "
                  f"{'yes' if r.health.ok else '; '.join(r.health.problems)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

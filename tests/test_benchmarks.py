"""The benchmark scripts' own logic (not their timings): preset variants and the Pareto join."""
import csv
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from tangle_gym.world import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def test_preset_variants_change_one_knob_and_their_hash():
    from bench_world import preset_config

    from tangle_gym.world import default_config

    base = default_config("default")
    assert preset_config("default") == base
    v = preset_config("default:solver.iterations=20,targets.n_links=12")
    assert (v.solver.iterations, v.targets.n_links, v.preset) == (20, 12, "default:solver.iterations=20,targets.n_links=12")
    assert v.solver.timestep == base.solver.timestep and v.magnet == base.magnet  # nothing else changed
    assert v.key() != base.key() and preset_config("default:solver.iterations=20").key() != v.key()
    for bad in ("default:iterations=20", "default:solver.iters=20", "default:solver.iterations"):
        with pytest.raises(SystemExit, match="section.field=value"):
            preset_config(bad)
    with pytest.raises(ValueError, match="iterations"):  # the config's own validation still applies
        preset_config("default:solver.iterations=0")


def test_abs_error_bars_are_the_interval_carried_onto_the_absolute_difference():
    from speed_vs_error import abs_error_bars

    # an interval that holds 0: the bar on |diff| stops at 0, not below it
    assert abs_error_bars(-0.001, 0.014) == [[pytest.approx(0.001)], [pytest.approx(0.014)]]
    assert abs_error_bars(0.02, 0.05) == [[pytest.approx(0.02)], [pytest.approx(0.05)]]
    # an interval clear of 0, either sign: symmetric, as the signed interval
    for d in (0.071, -0.071):
        assert abs_error_bars(d, 0.062) == [[pytest.approx(0.062)], [pytest.approx(0.062)]]


def test_pareto_join_uses_current_rows_and_marks_the_front():
    from bench_world import preset_config
    from pareto import summarise

    def row(kind, label, ratio, wall, key=None):
        return dict(kind=kind, preset=label, config_key=key or preset_config(label).key(), picking_ratio=str(ratio),
                    pick_wall_s=str(wall))

    acc = [row("accuracy", "reference", r, 90) for r in (0.0, 0.1)]
    acc += [row("accuracy", "default", r, 10) for r in (0.0, 0.2)]
    acc += [row("accuracy", "fast", r, 5) for r in (0.5, 0.7)]
    acc += [row("accuracy", "fast", 0.0, 5, key="stale")] * 5  # older physics: ignored
    speed = [row("speed", p, 0, t) for p, t in (("reference", 90), ("default", 10), ("default", 12), ("fast", 5))]
    s = {x["label"]: x for x in summarise(acc, speed)}
    assert s["default"]["diff"] == pytest.approx(0.05) and s["default"]["pick_s"] == pytest.approx(11)
    assert s["fast"]["diff"] == pytest.approx(0.55) and s["fast"]["n"] == 2
    assert s["reference"]["diff"] == 0.0


def test_pareto_compares_every_label_on_the_episodes_they_all_ran(capsys):
    """An accuracy CSV holding two designs (reference and default ran 4 episodes, fast 2 of them)
    is compared on the shared episodes only; too few shared episodes is an error."""
    from bench_world import preset_config
    from pareto import summarise

    def row(label, ep, ratio, kind="accuracy"):
        return dict(kind=kind, preset=label, config_key=preset_config(label).key(), n_targets="50", n_grains="50",
                    grain_type="4", target_type="spiky", pile_seed=str(ep % 2), pick_seed=str(ep),
                    picking_ratio=str(ratio), pick_wall_s="1")

    acc = [row("reference", e, r) for e, r in enumerate((0.0, 0.2, 0.9, 0.9))]
    acc += [row("default", e, r) for e, r in enumerate((0.1, 0.3, 0.0, 0.0))]
    acc += [row("fast", e, r) for e, r in ((0, 0.4), (1, 0.6))]
    speed = [row(lb, 0, 0, kind="speed") for lb in ("reference", "default", "fast")]
    s = {x["label"]: x for x in summarise(acc, speed)}
    assert {x["n"] for x in s.values()} == {2}
    assert s["default"]["diff"] == pytest.approx(0.1) and s["fast"]["diff"] == pytest.approx(0.4)
    assert "compared on the 2 episodes" in capsys.readouterr().err
    acc_far = [r for r in acc if r["preset"] != "fast"] + [row("fast", e, 0.5) for e in (7, 8)]
    s = {x["label"]: x for x in summarise(acc_far, speed)}
    assert "fast" not in s and s["default"]["n"] == 4  # fast shares no episode: skipped, said so
    assert "skipped fast" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no label"):  # nothing to compare: a clear error, not a crash
        summarise(acc, [dict(r, config_key="stale") for r in speed])


def test_pareto_counts_rows_by_their_physics_not_their_label():
    """A probe's rows count for a preset whose config is the probe's but for its name (a probe the
    preset adopted), and a preset's rows of older physics count for the probe that restores that
    physics, not for the preset; rows of the same episode that disagree are an error."""
    from bench_world import preset_config
    from pareto import summarise

    def row(label, ep, ratio, key_of=None, kind="accuracy"):
        # key_of: the label whose physics the row holds, hashed under the row's own name ``label``
        cfg = preset_config(key_of or label).replace(preset=label)
        return dict(kind=kind, preset=label, config_key=cfg.key(), n_targets="50", n_grains="50", grain_type="4",
                    target_type="spiky", pile_seed="0", pick_seed=str(ep), picking_ratio=str(ratio), pick_wall_s="1")

    assert preset_config("default:solver.iterations=30").replace(preset="default") == preset_config("default")
    acc = [row("reference", e, 0.0) for e in range(3)]
    acc += [row("default:solver.iterations=30", e, 0.1) for e in range(3)]  # the probe default adopted
    acc += [row("default", e, 0.4, key_of="default:solver.iterations=20") for e in range(3)]  # default's old physics
    speed = [row(lb, 0, 0, kind="speed") for lb in ("reference", "default", "default:solver.iterations=20")]
    s = {x["label"]: x for x in summarise(acc, speed)}
    assert s["default"]["diff"] == pytest.approx(0.1) and s["default"]["n"] == 3
    assert s["default:solver.iterations=20"]["diff"] == pytest.approx(0.4)
    with pytest.raises(SystemExit, match="two picking ratios"):
        summarise(acc + [row("default", 0, 0.9)], speed)


def test_phase_times_runs_variants_on_the_same_piles_and_leaves_the_scene_as_it_was(capsys):
    import mujoco
    from phase_times import main, timed_pick

    from tangle_gym.geometry import GrainSpec
    from tangle_gym.world import PickParams, World, default_config

    main(["--presets", "fast", "fast+speculative", "fast:solver.impact_substeps=1", "--nt", "3", "--ng", "2",
          "--seeds", "1", "--pile-preset", "fast"])
    out = capsys.readouterr().out
    rows = [ln.split() for ln in out.splitlines() if ln.split()[:2] in (["fast", "0"], ["fast+speculative", "0"],
                                                                       ["fast:solver.impact_substeps=1", "0"])]
    assert len(rows) == 3 and all(float(r[3]) > 0 for r in rows)  # picked, then pick s
    assert float(rows[2][8]) == 0.0 < float(rows[0][8])  # no impact sub-steps in the variant's drop
    with pytest.raises(SystemExit, match="other targets"):  # a variant of the strands cannot use these piles
        main(["--presets", "fast:targets.n_links=6", "--nt", "3", "--ng", "2", "--seeds", "1", "--pile-preset", "fast"])
    with pytest.raises(SystemExit, match="only \\+speculative"):
        main(["--presets", "fast+sleep", "--nt", "3", "--ng", "2", "--seeds", "1", "--pile-preset", "fast"])
    # the speculative flag is set for that pick only: the world's cached scene is shared
    w = World(default_config("fast"))
    pile, params = w.pile(0, "non-spiky", 3), PickParams(GrainSpec(4), grain_count=2)
    flags = w.scene(pile, params).model.opt.enableflags
    assert not flags & int(mujoco.mjtEnableBit.mjENBL_SPECULATIVE)
    timed_pick(w, pile, params, 0, speculative=True)
    assert w.scene(pile, params).model.opt.enableflags == flags


def test_bench_world_report_only_runs_nothing(tmp_path, capsys):
    """``--report-only`` prints the table of the planned episodes already in the CSV and runs none
    of the missing ones (asking for a report used to run whatever the plan lacked)."""
    from bench_world import main

    out = tmp_path / "acc.csv"
    base = ["accuracy", "--presets", "fast", "--nt", "3", "--ng", "2", "--piles", "1", "--out", str(out)]
    main(base + ["--episodes", "2"])
    before = out.read_text()
    capsys.readouterr()
    main(base + ["--episodes", "3", "--report-only"])
    text = capsys.readouterr().out
    assert "2 of 3 planned episodes" in text and "(1 not run)" in text
    assert out.read_text() == before
    assert [ln.split()[:2] for ln in text.splitlines() if ln.split()[:1] == ["fast"]] == [["fast", "2"]]
    with pytest.raises(SystemExit, match="nothing to report"):
        main(["speed", "--presets", "fast", "--sizes", "3,2", "--out", str(tmp_path / "none.csv"), "--report-only"])
    assert not (tmp_path / "none.csv").exists()


def test_bench_world_accuracy_reports_the_strands_the_clear_count_left_on_the_pile(tmp_path, capsys):
    """The accuracy table's last column: of the strands the rim rule counts (picked plus
    ``n_on_pile``), those the clear count left out as still on the pile; "n/a" for rows written
    before the column."""
    from bench_world import left_on_pile, main

    assert left_on_pile([{"n_picked": "1", "n_on_pile": "2"}, {"n_picked": "3", "n_on_pile": "0"}]) == "2/6"
    assert left_on_pile([{"n_picked": "1", "n_on_pile": "2"}, {"n_picked": "3"}]) == "n/a"
    assert left_on_pile([{"n_picked": "1", "n_on_pile": ""}]) == "n/a"
    out = tmp_path / "acc.csv"
    main(["accuracy", "--presets", "fast", "--nt", "3", "--ng", "2", "--piles", "1", "--episodes", "1",
          "--out", str(out)])
    row = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] == ["fast"]][0]
    (r,) = list(csv.DictReader(out.open()))
    assert row[-1] == f"{r['n_on_pile']}/{int(r['n_on_pile']) + int(r['n_picked'])}"


def test_bench_world_accuracy_judges_the_cached_piles_now(tmp_path, capsys):
    """With ``--cache-dir`` the accuracy report judges each cached pile again and reports the
    healthy picks on piles healthy now apart: a row's ``healthy`` was its pile's health when it
    was written (rows on a pile threaded through the wall read healthy before session 14)."""
    import json

    from bench_world import main

    out, cache = tmp_path / "acc.csv", tmp_path / "cache"
    args = ["accuracy", "--presets", "fast", "--nt", "3", "--ng", "2", "--piles", "2", "--episodes", "2",
            "--out", str(out), "--cache-dir", str(cache)]
    main(args)
    text = capsys.readouterr().out
    assert "flagged: none; not in the cache (not judged): none" in text and "piles healthy now" not in text
    pile0 = World("fast", cache_dir=cache).cached_pile(0, "non-spiky", 3)
    assert pile0 is not None and World("fast").cached_pile(0, "non-spiky", 3) is None  # no cache: nothing
    path = cache / f"pile-{pile0.key}.npz"
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    phases = json.loads(str(files["health"]))
    phases[-1]["targets_in_wall"] = 1  # as if the check had found a strand through the wall
    files["health"] = np.array(json.dumps(phases))
    np.savez(path, **files)
    main(args + ["--report-only"])
    text = capsys.readouterr().out
    assert "flagged: fast 0;" in text and "healthy picks on piles healthy now (1 of 2 rows):" in text
    tables = [ln.split()[:2] for ln in text.splitlines() if ln.split()[:1] == ["fast"]]
    assert tables == [["fast", "2"], ["fast", "1"]]  # all rows, then those on healthy piles


def test_grain_model_probe_parses_grain_models_and_runs_one(capsys, monkeypatch):
    from grain_model_probe import grain, main

    g = grain("beads,friction=1.0", 4)
    assert (g.cross_section, g.material.friction, g.material.name) == ("beads", 1.0, "acrylic")
    assert grain("square", 2).material.friction == grain("round", 2).material.friction
    g = grain("round,torsional=0.005,rolling=1e-4", 4)
    assert (g.material.torsional_friction, g.material.rolling_friction, g.material.friction) == (0.005, 1e-4, 0.5)
    for bad in ("round,mu=1", "round,friction="):
        with pytest.raises(SystemExit, match="friction=F"):
            grain(bad, 4)
    with pytest.raises(ValueError, match="cross_section"):
        grain("bumpy", 4)
    assert main(["--mass-g", "0.5", "--time", "0.1", "--models", "round", "square", "--pour-tilts", "35", "90"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] in (["round"], ["square"])]
    assert [r[:2] for r in rows] == [["round", "35"], ["square", "35"], ["round", "90"], ["square", "90"]]
    assert all(0 <= int(r[4]) <= int(r[2]) for r in rows)  # escaped of the grains
    # every model at every preset variant, each under its own heading; a bad variant fails first
    import grain_model_probe

    seen, real = [], grain_model_probe.hourglass_escape
    monkeypatch.setattr(grain_model_probe, "hourglass_escape",
                        lambda cfg, *a, **kw: seen.append(cfg.solver.impratio) or real(cfg, *a, **kw))
    assert main(["--mass-g", "0.3", "--time", "0.1", "--models", "round", "--presets", "fast",
                 "fast:solver.impratio=10.0"]) == 0
    assert seen == [1.0, 10.0]
    out = capsys.readouterr().out.splitlines()
    heads = [i for i, ln in enumerate(out) if ln.startswith("--- preset")]
    assert [out[i] for i in heads] == ["--- preset fast", "--- preset fast:solver.impratio=10.0"]
    assert all(out[i + 1].split()[0] == "round" for i in heads)
    with pytest.raises(SystemExit, match="bad preset change"):
        main(["--presets", "fast:solver.impratio"])
    assert main(["--packing", "--time", "0.05", "--type", "4", "--models", "round"]) == 0  # 160 grains
    row = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] == ["round"]]
    assert row[0][2:4] == ["all", "160"] and 0.02 < float(row[0][5]) < 0.7


def test_entanglement_criteria_counts_agree_with_count_entanglements(capsys):
    from entanglement_criteria import criteria, main

    from tangle_gym.geometry import count_entanglements

    rng = np.random.default_rng(0)
    polys = []
    for _ in range(40):  # L grains near each other, at random orientations
        q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        polys.append(rng.random(3) * 0.02 + np.array([[0.01, 0, 0], [0, 0, 0], [0, 0.01, 0]]) @ q.T)
    res = criteria(polys, [0.0, 0.0015])
    e0, e1 = count_entanglements(polys).E_c, count_entanglements(polys, tolerance=0.0015).E_c
    assert res["all, tol 0 mm"] == pytest.approx(e0) and res["all, tol 1.5 mm"] == pytest.approx(e1)
    assert res["(iii)"] >= res["(iii)+(ii)"] >= res["all, tol 1.5 mm"] >= res["all, tol 0 mm"] and e1 > e0
    assert main(["--types", "4", "--time", "0.05", "--mass-g", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "type 4: 5 grains" in out and "all, tol 1.5 mm" in out


def test_drop_column_grows_with_the_grain_count(capsys):
    """drop_column.py measures the pick's own grain placement: more grains, more layers, a taller
    column; a layer of type-3 grains holds fewer grains than one of type 4 (larger grains)."""
    from drop_column import column, main

    from tangle_gym.world import World

    w = World("fast")
    c = {(t, n): column(w, t, n) for t in (3, 4) for n in (20, 60)}
    for t in (3, 4):
        assert c[t, 60]["layers"] > c[t, 20]["layers"] >= 1 and c[t, 60]["height"] > c[t, 20]["height"] > 0
    assert c[3, 60]["layers"] > c[4, 60]["layers"]
    assert main(["--types", "0", "--n-grains", "10", "--preset", "fast"]) == 0
    assert "lowest grain lands at 1.40 m/s" in capsys.readouterr().out


def test_constant_density_widens_the_container_with_the_counts():
    from bench_world import preset_config, sized

    assert sized("default", "100,100", False) == "default"
    assert preset_config(sized("default", "50,50", True)).container.diameter == pytest.approx(0.1)
    wide = preset_config(sized("default", "200,200", True))
    assert wide.container.diameter == pytest.approx(0.2) and wide.container.height == pytest.approx(0.06)
    both = preset_config(sized("fast:solver.iterations=9", "100,100", True))
    assert (both.solver.iterations, both.container.diameter) == (9, pytest.approx(0.1414, abs=1e-4))


def test_pile_reach_counts_far_contacts_within_the_target_contacts(capsys):
    from pile_reach import PHASES, main

    main(["--preset", "fast", "--nt", "4", "--ng", "3", "--seeds", "1", "--target-type", "non-spiky"])
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[2:3] and ln.split()[2] in PHASES]
    assert [r[2] for r in rows] == list(PHASES)
    for r in rows:
        contacts, tt, far = int(r[4]), int(r[5]), [int(x) for x in r[6::2]]
        assert 0 <= far[2] <= far[1] <= far[0] <= tt <= contacts  # farther radii: fewer candidates
        assert all(0.0 <= float(x) <= 1.0 for x in r[7::2])
    assert sum(int(r[4]) for r in rows) > 0


def test_step_profile_takes_a_preset_variant(capsys):
    from step_profile import main

    main(["--preset", "fast:container.diameter=0.05", "--nt", "3", "--ng", "2", "--steps", "2"])
    text = capsys.readouterr().out
    assert "fast:container.diameter=0.05: 3 non-spiky targets" in text
    phases = [ln.split()[0] for ln in text.splitlines() if ln.split()[:1] and ln.split()[0] in ("drop", "approach", "lift", "hold")]
    assert phases == ["drop", "approach", "lift", "hold"]
    for ln in text.splitlines():
        f = ln.split()
        if f[:1] and f[0] in phases:  # J nnz and AR nnz per row: a sparse model's, at least one each
            assert len(f) == 9 and 1.0 <= float(f[7]) and (1.0 <= float(f[8]) or f[8] == "n/a")


def test_step_profile_options_time_the_primal_solvers_too(capsys):
    from step_profile import main

    main(["--preset", "fast:container.diameter=0.05", "--nt", "3", "--ng", "2", "--steps", "2", "--options"])
    opts = {ln.split(":")[0].strip(): ln for ln in capsys.readouterr().out.split("solver options")[1].splitlines()[1:]}
    for name in ("iterations 5", "Newton 2", "Newton 5", "CG 20", "CG 50", "thread pool 2"):
        assert name in opts and opts[name].rstrip().endswith("x)"), opts  # timed; no warning on this tiny scene


def test_step_profile_options_time_frictionless_spike_spike_contacts_on_spiky_piles_only(capsys):
    from step_profile import main

    def options(target_type):
        main(["--preset", "fast:container.diameter=0.05", "--nt", "3", "--ng", "2", "--steps", "2", "--options",
              "--target-type", target_type])
        return {ln.split(":")[0].strip(): ln for ln in capsys.readouterr().out.split("solver options")[1].splitlines()[1:]}

    spiky = options("spiky")
    assert "spike-spike condim 1" in spiky and spiky["spike-spike condim 1"].rstrip().endswith("x)"), spiky
    assert "spike-spike condim 1" not in options("non-spiky")


def test_stress_prints_both_penetration_readings_and_the_verdict(capsys):
    from stress import main

    main(["--presets", "fast", "--cases", "single strand"])
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith("    single strand")]
    assert len(rows) == 1
    f = rows[0]
    assert f[2] == "fast" and len(f) == 16 and f[15] in ("True", "False")
    pen, geo = float(f[11]), float(f[12])
    assert 0 <= pen < 1.5 and 0 <= geo < 1.5 and f[13] in ("0/1", "1/1") and float(f[14]) > 0


def test_step_profile_times_saved_states_of_the_same_scene_only(tmp_path, capsys):
    """--save-states then --load-states times the very same states (same contacts and rows in
    every phase: what lets two MuJoCo versions be timed alike); another scene's are refused."""
    from step_profile import main

    states = tmp_path / "s.npz"
    base = ["--preset", "fast", "--nt", "3", "--ng", "4", "--steps", "2"]

    def table(text):
        return {ln.split()[0]: ln.split()[2:4] for ln in text.splitlines()
                if ln.split()[:1] and ln.split()[0] in ("drop", "approach", "lift", "hold")}

    main(base + ["--save-states", str(states)])
    saved = table(capsys.readouterr().out)
    main(base + ["--load-states", str(states)])
    text = capsys.readouterr().out
    assert f"states from {states} (saved by MuJoCo" in text
    assert table(text) == saved and len(saved) == 4
    with np.load(states) as z:  # the hold's state in every phase's place: every phase reads the hold's
        d = {k: z[k] for k in z.files}
    for ph in ("drop", "approach", "lift"):
        for k in range(4):
            d[f"{ph}_{k}"] = d[f"hold_{k}"]
    np.savez(tmp_path / "h.npz", **d)
    main(base + ["--load-states", str(tmp_path / "h.npz")])
    assert set(map(tuple, table(capsys.readouterr().out).values())) == {tuple(saved["hold"])}
    assert len(set(map(tuple, saved.values()))) > 1  # the phases' own states differ (so the swap shows)
    with pytest.raises(SystemExit, match="states of another scene"):
        main(["--preset", "fast", "--nt", "3", "--ng", "5", "--steps", "2", "--load-states", str(states)])


def test_speed_vs_error_front_treats_errors_equal_but_for_rounding_as_a_tie():
    """A slower setting whose |ratio error| equals a faster one's but for float rounding is not on
    the front (session 37: 28 and 32 strands of 400 against reference's 30 put a 10 s setting on it)."""
    from speed_vs_error import _pareto

    ref, fast, slow = 30 / 400, 32 / 400, 28 / 400
    assert abs(slow - ref) < abs(fast - ref)  # the rounding the front must not read
    pts = [(15.0, 0.0), (3.0, abs(fast - ref)), (10.0, abs(slow - ref)), (2.0, 0.0125), (12.0, 0.2)]
    assert _pareto(pts) == [0, 1, 3]
    assert _pareto([(1.0, 0.1), (1.0, 0.1)]) == [0, 1]  # equal points both stay


def test_speed_vs_error_resumes_and_never_reports_rows_of_other_physics(tmp_path, capsys):
    """Picks and deterministic rows carry their physics' key: a resumed run skips what is current,
    re-measures what is not, and reports only current rows; a CSV without keys is refused."""
    import csv

    from speed_vs_error import DET_FIELDS, _settings, main

    out = tmp_path / "sve.csv"
    det = tmp_path / "sve_deterministic.csv"
    argv = ["--episodes", "2", "--piles", "1", "--nt", "3", "--ng", "2", "--settings", "preset fast",
            "--out", str(out), "--plot", ""]
    main(argv)
    rows = list(csv.DictReader(out.open()))
    assert sorted((r["setting"], r["pick_seed"]) for r in rows) == [("preset fast", "0"), ("preset fast", "1"),
                                                                     ("reference", "0"), ("reference", "1")]
    keys = {n: c.key() for n, c in _settings().items()}
    assert all(r["config_key"] == keys[r["setting"]] for r in rows)
    # each pick records the strands above the rim that the clear count left out, and the report sums them
    assert all(r["n_on_pile"].isdigit() for r in rows)
    ref_left = sum(int(r["n_on_pile"]) for r in rows if r["setting"] == "reference")
    ref_rim = ref_left + sum(int(r["n_picked"]) for r in rows if r["setting"] == "reference")
    ref_line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] == ["reference"])
    assert ref_line.split()[-1] == f"{ref_left}/{ref_rim}"
    drows = list(csv.DictReader(det.open()))
    assert [r["setting"] for r in drows] == ["reference", "preset fast"] and list(drows[0]) == DET_FIELDS
    main(argv)  # resumed: nothing new
    assert len(list(csv.DictReader(out.open()))) == 4 and len(list(csv.DictReader(det.open()))) == 2
    # a deterministic row of other physics is re-measured, and only the current one is reported
    text = det.read_text().replace(keys["preset fast"], "stale")
    det.write_text(text.replace(drows[1]["sag_error_spiky_m"], "0.99999"))
    capsys.readouterr()
    main(argv)
    drows = list(csv.DictReader(det.open()))
    assert [r["config_key"] for r in drows] == [keys["reference"], "stale", keys["preset fast"]]
    report = capsys.readouterr().out
    assert "999.99" not in report and "preset fast" in report
    # another scene or pile design into the same CSVs: its own episodes, none of the first run's
    capsys.readouterr()
    main(argv[:3] + ["2"] + argv[4:])  # --piles 2: episode 1 is on pile 1 now
    rows = list(csv.DictReader(out.open()))
    assert sorted((r["setting"], r["pile_seed"], r["pick_seed"]) for r in rows)[-3:] == [
        ("reference", "0", "0"), ("reference", "0", "1"), ("reference", "1", "1")]
    assert len(rows) == 6 and "  2 " in capsys.readouterr().out  # the report: 2 episodes a setting
    det.write_text("setting,sag_error_nonspiky_m,sag_error_spiky_m,energy_gain_lift_m,energy_drift_J\n"
                   "reference,0.1,0.1,0,0\n")  # written before the key column
    with pytest.raises(SystemExit, match="config_key"):
        main(argv)
    out.write_text("setting,config_key,pile_seed,pick_seed\nreference,x,0,0\n")  # no scene columns
    with pytest.raises(SystemExit, match="n_targets"):
        main(argv + ["--report-only"])


def test_speed_vs_error_retime_takes_the_times_of_one_run_and_checks_its_picks(tmp_path, capsys):
    """--retime: the pick times of the settings re-run in another CSV replace the main CSV's (and only
    theirs); a re-run episode that picked otherwise, or a re-time without reference, is refused."""
    import csv

    from speed_vs_error import FIELDS, _settings, main

    keys = {n: c.key() for n, c in _settings().items()}

    def write(path, rows):
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=FIELDS)
            w.writeheader()
            for setting, seed, picked, wall in rows:
                w.writerow(dict(setting=setting, config_key=keys[setting], n_targets=3, n_grains=2, grain_type=4,
                                target_type="spiky", pile_seed=0, pick_seed=seed, n_picked=picked,
                                picking_ratio=picked / 3, pick_wall_s=wall, pile_wall_s=1.0, healthy=1,
                                max_penetration_ratio=0.5, problems=""))

    out, again = tmp_path / "sve.csv", tmp_path / "again.csv"
    main_rows = [(s, e, p, w) for s, w in (("reference", 30.0), ("preset fast", 3.0), ("iterations=10", 10.0))
                 for e, p in ((0, 0), (1, 1))]
    write(out, main_rows)
    argv = ["--episodes", "2", "--piles", "1", "--nt", "3", "--ng", "2", "--out", str(out), "--plot", "",
            "--report-only"]
    main(argv)
    plain = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines() if ln.strip()}
    assert plain["preset"][4] == "10.0"  # "preset fast": 30 / 3 s
    assert plain["reference"][-1] == "n/a"  # rows without n_on_pile: the left-out strands are not known
    # a CSV of the columns before n_on_pile (session 37) is still read by a report
    old_cols = [f for f in FIELDS if f != "n_on_pile"]
    text = out.read_text().splitlines()
    out.write_text("\n".join([",".join(old_cols)] + [ln.rsplit(",", 1)[0] for ln in text[1:]]) + "\n")
    main(argv)
    assert {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines() if ln.strip()} == plain
    write(again, [("reference", 0, 0, 8.0), ("reference", 1, 1, 8.0), ("preset fast", 0, 0, 2.0)])
    main(argv + ["--retime", str(again)])
    lines = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines() if ln.strip()}
    assert lines["reference*"][2] == "8.00" and lines["preset"][1] == "fast*" and lines["preset"][3] == "2.00"
    assert lines["preset"][4] == "4.0"  # re-timed together: 8 / 2 s
    assert lines["iterations=10"][2] == "10.00" and lines["iterations=10"][3] == "0.8"  # not re-timed: its own time
    main(argv + ["--retime", str(again), "--plot", str(tmp_path / "front.png")])  # the plot is written
    assert (tmp_path / "front.png").stat().st_size > 10_000
    write(again, [("reference", 0, 0, 8.0), ("preset fast", 1, 0, 2.0)])  # episode 1 picked 1 in the main CSV
    with pytest.raises(SystemExit, match="not the same episodes"):
        main(argv + ["--retime", str(again)])
    write(again, [("preset fast", 0, 0, 2.0)])
    with pytest.raises(SystemExit, match="no reference"):
        main(argv + ["--retime", str(again)])


def test_mujoco_version_probe_exact_distance_and_shallow_contacts():
    """The probe's exact capsule-to-box distance on constructed poses, and MuJoCo's reported
    distances matching it for contacts shallower than the capsule's radius (exact within
    0.007 mm at 4.0.1 and 4.1.0; deeper ones differ between versions, docs/performance.md)."""
    from mujoco_version_probe import SPIKE_HALF_LENGTH, SPIKE_RADIUS, WALL_HALF, capsule_box, exact_signed_distance

    z, x = np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]])
    gap = exact_signed_distance(np.array([[WALL_HALF[0] + SPIKE_RADIUS + 0.001, 0.0, 0.0]]), z)
    assert gap == pytest.approx([0.001], abs=1e-9)  # standing beside the face, 1 mm clear
    end_on = exact_signed_distance(np.array([[WALL_HALF[0] + SPIKE_HALF_LENGTH, 0.0, 0.0]]), x)
    assert end_on == pytest.approx([-SPIKE_RADIUS], abs=1e-9)  # its tip's segment end on the face
    inside = exact_signed_distance(np.array([[0.0, 0.0, 0.0]]), z)
    assert inside == pytest.approx([-(WALL_HALF[0] + SPIKE_RADIUS)], abs=1e-9)
    reported, exact = capsule_box(400, seed=1)
    shallow = np.isfinite(reported) & (exact > -SPIKE_RADIUS)
    assert shallow.sum() > 20
    assert np.abs(reported[shallow] - exact[shallow]).max() < 2e-5
    assert np.isnan(reported[exact > 1e-4]).all()  # no contact reported at a clear gap


def test_pile_health_prints_a_row_a_pile_with_the_threaded_strands_per_phase(capsys):
    from pile_health import main

    main(["--presets", "fast", "fast:container.strand_wall_thickness=0.004", "--targets", "3", "--seeds", "2",
          "--target-types", "non-spiky"])
    out = capsys.readouterr().out
    rows = [ln.split("|")[1:-1] for ln in out.splitlines() if ln.startswith("| fast") and "non-spiky |" in ln]
    piles = [r for r in rows if len(r) == 9]
    assert [(r[0].strip(), r[2].strip()) for r in piles] == [("fast", "0"), ("fast", "1"),
                                                            ("fast:container.strand_wall_thickness=0.004", "0"),
                                                            ("fast:container.strand_wall_thickness=0.004", "1")]
    for r in piles:
        assert r[3].strip() in ("True", "False") and len(r[5].split("/")) == 3  # pour, shake, settle
        assert all(p.split()[0] in ("pour", "shake", "settle") for p in r[7].split(", "))
        assert all(p.split()[0] in ("pour", "shake", "settle") for p in r[8].split(", "))  # the geometric reading
    summary = [r for r in rows if len(r) == 5]
    assert [r[2].strip() for r in summary] == ["2", "2"]


def test_pile_health_audit_finds_a_strand_embedded_in_the_wall(tmp_path, capsys):
    """``--audit`` judges cached piles in their final state: a clean pile has no embedded strand;
    the same file with strand 0's root link moved to a wall stave's mid-plane has one."""
    import mujoco
    from pile_health import audit, embedded_strands

    from tangle_gym.world import World, build_scene, default_config

    cfg = default_config("fast")
    pile = World(cfg, cache_dir=tmp_path).pile(0, "non-spiky", 3)
    assert embedded_strands(cfg, pile)[0].size == 0
    (path,) = tmp_path.glob("pile-*.npz")
    sc = build_scene(cfg, (), 3, "non-spiky")
    m = sc.model
    root = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
            and m.jnt_bodyid[j] in sc.target_bodies[0]][0]
    a = m.jnt_qposadr[root]
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    t = cfg.container.strand_wall_thickness
    # the root link along y (tangent to stave 0), its stem's centre line at the stave's mid-plane
    files["qpos"][a:a + 7] = [cfg.container.diameter / 2 + t / 2, -0.005, 0.02, np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    np.savez(path, **files)
    rows = audit(["fast"], tmp_path)
    assert [(r["n_targets"], r["target_type"], r["seed"], r["embedded"]) for r in rows] == [(3, "non-spiky", 0, 1)]
    assert rows[0]["deepest"] >= 0.99
    assert "| fast | 3 non-spiky | 1 | 1 | 1.0, 1 | " in capsys.readouterr().out
    # a pile the preset poured before session 17 (the old placement) is judged too, and labelled so
    old = cfg.replace(targets=dataclasses.replace(cfg.targets, arc_start="tangent"))
    World(old, cache_dir=tmp_path).pile(1, "non-spiky", 3)
    rows = audit(["fast"], tmp_path)
    assert sorted((r["preset"], r["seed"]) for r in rows) == [("fast", 0), ("fast (tangent)", 1)]
    assert "| fast (tangent) | 3 non-spiky | 1 |" in capsys.readouterr().out


def test_pile_health_placed_reads_how_far_the_placed_strands_reach():
    """``--placed``: the current placement keeps 50 spiky strands clear of the wall; the old one
    ("tangent") starts spikes inside it, and the table says so."""
    from pile_health import placed

    new, old = placed(["fast", "fast:targets.arc_start=tangent"], [50], 1, ["spiky"])
    assert new["reach"] < 0 and new["wall_contacts"] == 0
    assert old["reach"] > 0.002 and old["wall_contacts"] > 0 and old["geometric"] > 0.9


def test_packing_vs_error_pairs_seeds_skips_strand_knobs_and_resumes(tmp_path, capsys):
    """The packing half of the sweep: strand and protocol knobs are not run (a grain-only scene
    cannot tell them from reference), each setting's difference is paired by seed against
    reference's rows, a resumed run measures nothing new and a row of other physics is never
    reported."""
    import csv

    from packing_vs_error import FIELDS, _settings, main

    out = tmp_path / "pve.csv"
    argv = ["--settings", "preset fast", "links=8", "--types", "0", "--seeds", "2", "--segments", "8",
            "--time", "0.05", "--out", str(out)]
    table = main(argv)
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == FIELDS
    assert sorted((r["setting"], r["seed"]) for r in rows) == [("preset fast", "0"), ("preset fast", "1"),
                                                               ("reference", "0"), ("reference", "1")]
    keys = {n: c.settle_key() for n, c in _settings().items()}
    assert all(r["config_key"] == keys[r["setting"]] for r in rows)
    assert "not run: links=8" in capsys.readouterr().out
    pf = {(r["setting"], r["seed"]): float(r["packing_fraction"]) for r in rows}
    fast = next(t for t in table if t["setting"] == "preset fast")
    paired = [pf[("preset fast", s)] - pf[("reference", s)] for s in "01"]
    assert fast["diff"] == pytest.approx(np.mean(paired)) and fast["n"] == 2
    assert all(0.0 < v < 0.9 for v in pf.values()), pf  # 8 bars lie in one layer: a low fraction
    main(argv)  # resumed: nothing new
    assert len(list(csv.DictReader(out.open()))) == 4
    # a row of other physics (a stale key) is neither reported nor taken for the current one
    text = out.read_text().replace(keys["preset fast"], "stale")
    out.write_text(text.replace(rows[2]["packing_fraction"], "0.99999") if rows[2]["setting"] == "preset fast" else text)
    table = main(argv + ["--report-only"])
    assert [t["setting"] for t in table] == ["reference"]


def test_grain_reach_repeats_the_grid_episode_and_counts_touched_strands(capsys):
    from grain_reach import main

    from tangle_gym.experiments import picking_grid

    main(["--preset", "fast", "--nt", "10", "--ng", "10", "--seeds", "2", "--target-type", "non-spiky"])
    lines = capsys.readouterr().out.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("picked / touched by"))
    rows, depth = [ln.split() for ln in lines[at - 2:at]], lines[at + 2].split()
    for s, row in enumerate(rows):
        nt, touched, share, lift, lift_share, picked = (int(row[1]), int(row[3]), float(row[4]), int(row[5]),
                                                        float(row[6]), int(row[7]))
        assert int(row[2]) == s and nt == 10 and 0 < touched <= nt and 0 <= lift <= nt and 0 <= picked <= nt
        assert share == pytest.approx(touched / nt, abs=1e-3) and lift_share == pytest.approx(lift / nt, abs=1e-3)
        assert 0.0 < float(row[8]) < 0.2 and np.isfinite(float(row[9]))  # pile top inside the container; depth
        held, carried = int(row[10]), int(row[11])
        assert 0 <= held <= min(touched, picked) and 0 <= carried <= picked - held
        # the grid's own episode: the same pick as the grid's row of this task
        assert picking_grid.replica(4, "non-spiky", 10, 10, s, s, "fast")["picked"] == picked
    # the depth table sorts every strand touched when the magnet is on into one bin, the held ones as picked
    assert depth[:2] == ["non-spiky", "10"]
    cells = [c.split("/") for c in depth[2:] if "/" in c]  # "held/touched (share)" or "-" a bin
    assert sum(int(b) for _, b in cells) == sum(int(r[3]) for r in rows)
    assert sum(int(a) for a, _ in cells) == sum(int(r[10]) for r in rows)
    # and, again, into at the wall or clear of it, and by the height of its lowest link
    for title in ("picked / touched by whether", "picked / touched by the height"):
        at = next(i for i, ln in enumerate(lines) if ln.startswith(title))
        table = lines[at + 2].split()
        cells = [c.split("/") for c in table[2:] if "/" in c]
        assert table[:2] == ["non-spiky", "10"] and sum(int(b) for _, b in cells) == sum(int(r[3]) for r in rows)
        assert sum(int(a) for a, _ in cells) == sum(int(r[10]) for r in rows)


def test_pick_variants_start_every_pick_from_the_same_pile(tmp_path, capsys):
    """A variant with the preset's physics (only its name differs) picks exactly what the preset
    does on the same pile and seed: the pairing starts both from the same state.  A variant that
    changes the pile's bodies is refused."""
    from pick_variants import FIELDS, main

    p = "fast:container.diameter=0.05"
    same, cg = p + ",solver.iterations=10", p + ",solver.solver='CG',solver.iterations=50"
    out = tmp_path / "v.csv"
    rows = main(["--preset", p, "--variants", same, cg, "--nt", "3", "--ng", "3", "--episodes", "0:0", "0:1",
                 "--out", str(out)])
    assert [r["variant"] for r in rows] == [p, same, cg] * 2
    for i in (0, 3):
        assert rows[i]["healthy"] and rows[i]["contact_time"] > 0
        for k in ("n_picked", "n_on_pile", "grains_lifted", "contact_time", "sim_s", "healthy"):
            assert rows[i + 1][k] == rows[i][k], k
    text = capsys.readouterr().out
    assert f"{same}: " in text and "x), " in text
    with out.open() as f:
        assert next(iter(f)).strip().split(",") == FIELDS and len(f.readlines()) == 6
    with pytest.raises(SystemExit, match="targets or the container"):
        main(["--preset", p, "--variants", p + ",targets.n_links=6", "--nt", "3", "--ng", "3"])


def test_maximal_strands_twin_starts_from_the_worlds_very_state(capsys):
    """The maximal-coordinate probe's twin: same link masses, every link's pose and velocity mapped
    exactly from a state of the world; its bending torques vanish at rest and oppose a bend."""
    import mujoco
    from maximal_strands import ExplicitBending, build_twin, main, map_state

    from tangle_gym.geometry import GrainSpec
    from tangle_gym.world import PickParams, default_config

    w = World(default_config("fast"))
    pile = w.pile(0, "spiky", 3)
    scene = w.scene(pile, PickParams(GrainSpec(4), grain_count=2))
    m0 = scene.model
    d0 = mujoco.MjData(m0)
    rng = np.random.default_rng(0)
    d0.qpos[:scene.n_target_qpos] = pile.qpos  # the settled strands (the grains wait at the origin)
    d0.qvel[:] = rng.normal(0, 0.1, m0.nv)
    state = (d0.qpos.copy(), d0.qvel.copy(), d0.mocap_pos.copy(), d0.xfrc_applied.copy())
    mujoco.mj_forward(m0, d0)
    for bending in (False, True):
        m, ids = build_twin(scene, bending)
        joints = int((m0.body_parentid[scene.target_bodies] != 0).sum())  # a link with a parent link
        assert m.neq == (2 if bending else 1) * joints
        np.testing.assert_allclose(m.body_mass[ids], m0.body_mass[scene.target_bodies])
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.mocap_pos[:], d.xfrc_applied[:] = map_state(scene, m, ids, state)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.xpos[ids], d0.xpos[scene.target_bodies], atol=1e-12)
        v0, v1 = np.zeros(6), np.zeros(6)
        for b0, b1 in zip(scene.target_bodies.ravel(), ids.ravel()):
            mujoco.mj_objectVelocity(m0, d0, mujoco.mjtObj.mjOBJ_BODY, b0, v0, 0)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b1, v1, 0)
            np.testing.assert_allclose(v1, v0, atol=1e-9)
    m, ids = build_twin(scene, False)
    bend = ExplicitBending(scene, m, ids)
    d = mujoco.MjData(m)  # qpos0: every strand in its rest shape, at rest
    bend(m, d)
    assert np.abs(d.xfrc_applied[ids, 3:]).max() < 1e-12
    # turn a tip link (a child, no link's parent) by 0.1 rad about the world's z: the torque on it is
    # -k * 0.1 about z, and its parent takes the opposite
    k = next(i for i, c in enumerate(bend.c) if c not in set(bend.p.tolist()))
    c = bend.c[k]
    qa = m.jnt_qposadr[m.body_jntadr[c]]
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.array([np.cos(0.05), 0, 0, np.sin(0.05)]), d.qpos[qa + 3:qa + 7].copy())
    d.qpos[qa + 3:qa + 7] = q
    mujoco.mj_kinematics(m, d)
    bend.base = None
    bend(m, d)
    assert d.xfrc_applied[c, 5] == pytest.approx(-bend.k * 0.1, rel=1e-6)
    np.testing.assert_allclose(d.xfrc_applied[bend.p[k], 3:], -d.xfrc_applied[c, 3:], atol=1e-15)
    main(["--preset", "fast", "--nt", "3", "--ng", "2", "--steps", "2", "--repeats", "1"])
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()
            if ln.split()[:1] and ln.split()[0] in ("drop", "approach", "lift", "hold")]
    assert len(rows) == 16 and all(r[-1] == "0" for r in rows)  # 4 phases x 4 models, no warning

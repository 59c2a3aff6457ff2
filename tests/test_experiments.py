import csv

import numpy as np
import pytest
from scipy import stats

from tangle_gym.experiments.fitting import bca_interval, compare_table, fit_exponential, fit_power
from tangle_gym.world import default_config


def _open_figures() -> set:
    """matplotlib's open figures: an experiment's run closes the figure it saved (a long-running
    caller, the grid's resumes or a notebook, would keep every one open)."""
    import matplotlib.pyplot as plt

    return set(plt.get_fignums())


def test_fits_recover_known_constants_from_noisy_synthetic_data():
    rng = np.random.default_rng(0)
    x = np.repeat(np.arange(5.0), 20)
    y = 0.31 * np.exp(-0.43 * x) * (1 + 0.02 * rng.standard_normal(x.size))
    a, b = fit_exponential(x, y)
    assert a == pytest.approx(0.31, rel=0.02) and b == pytest.approx(-0.43, rel=0.03)
    xp = np.repeat(np.arange(1.0, 5.0), 20)
    yp = 3.5 * xp**0.57 * (1 + 0.02 * rng.standard_normal(xp.size))
    a, b = fit_power(xp, yp)
    assert a == pytest.approx(3.5, rel=0.02) and b == pytest.approx(0.57, rel=0.03)
    t = compare_table("y = a x^b", {"a": a, "b": b}, {"a": 3.5, "b": 0.57})
    assert "rel. diff" in t and "3.5" in t
    with pytest.raises(ValueError):
        fit_exponential([1, 1], [2, 3])  # one distinct x
    with pytest.raises(ValueError):
        fit_power([0, 1, 2], [1, 2, 3])


def test_packing_quick_mode_outputs(tmp_path):
    from tangle_gym.experiments import packing

    out = tmp_path / "packing"
    figs = _open_figures()
    assert packing.main(["--quick", "--replicas", "1", "--preset", "fast", "--sweeps", "types", "--out", str(out)]) == 0
    with open(out / "packing.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 and set(packing.TASK_FIELDS + packing.RESULT_FIELDS) <= set(rows[0])
    # keyed by the settle key: a change of the pick's physics keeps the granular rows
    assert {r["config_key"] for r in rows} == {default_config("fast").settle_key()}
    pf = {int(r["n_corners"]): float(r["packing_fraction"]) for r in rows}
    assert all(0.02 < v < 0.7 for v in pf.values()), pf
    assert pf[0] > pf[4]  # the paper's trend: complex grains pack loosely
    assert all(int(r["n_segments"]) <= 200 for r in rows)
    assert (out / "packing.png").stat().st_size > 1000 and _open_figures() <= figs
    # resumes: a second run computes nothing new and keeps the rows
    assert packing.main(["--quick", "--replicas", "1", "--preset", "fast", "--sweeps", "types", "--out", str(out)]) == 0
    with open(out / "packing.csv") as f:
        assert len(list(csv.DictReader(f))) == 5


def test_packing_mass_and_ratio_sweeps_cover_every_grain_type(tmp_path, capsys):
    """Fig. 1D and 1F are per grain type in the paper (over 60 % variation with mass for N_c = 0,
    under 5 % for N_c = 4): the plan sweeps every type (``--types`` restricts) at equal masses,
    and the report prints each type's variation."""
    import argparse

    from tangle_gym.experiments import packing
    from tangle_gym.geometry import GrainSpec

    a = argparse.Namespace(quick=False, replicas=1, seed=0, preset="fast", sweeps=["mass", "ratio"], types=None)
    tasks = packing.plan(a)
    assert {t["n_corners"] for t in tasks if t["sweep"] == "mass"} == set(range(5)) == \
        {t["n_corners"] for t in tasks if t["sweep"] == "ratio"}
    for c in range(5):
        spec = GrainSpec(c, material="acrylic")
        mass = [t for t in tasks if t["sweep"] == "mass" and t["n_corners"] == c]
        assert [t["n_grains"] for t in mass] == [max(1, round(g / 1000 / spec.mass)) for g in (1, 5, 10, 20, 30)]
        ratio = [t for t in tasks if t["sweep"] == "ratio" and t["n_corners"] == c]
        assert {t["n_grains"] for t in ratio} == {800 // (c + 1)}  # the types sweep's 800 segments
        assert [t["container_diameter"] for t in ratio] == [round(q * spec.diameter, 5) for q in (2, 3, 4, 5, 6)]
    a.types = [0, 4]
    assert {t["n_corners"] for t in packing.plan(a)} == {0, 4}
    rows = [dict(sweep="mass", n_corners=c, material="acrylic", mass_g=g, d_c_over_d_g=5.0,
                 packing_fraction=(0.3 + 0.01 * g) if c == 0 else 0.2) for c in (0, 4) for g in (1, 10, 20)]
    packing.report(rows, tmp_path)
    out = capsys.readouterr().out
    assert "mass sweep, type 0" in out and "mass sweep, type 4" in out
    assert "(max - min) / min: 61%" in out and "(max - min) / min: 0%" in out


def test_entanglement_quick_mode_outputs(tmp_path):
    from tangle_gym.experiments import entanglement

    out = tmp_path / "ent"
    figs = _open_figures()
    assert entanglement.main(["--quick", "--replicas", "1", "--preset", "fast", "--types", "1", "4",
                              "--out", str(out)]) == 0
    with open(out / "entanglement.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and set(entanglement.TASK_FIELDS + entanglement.RESULT_FIELDS) <= set(rows[0])
    assert {r["config_key"] for r in rows} == {default_config("fast").settle_key()}
    for r in rows:
        assert 0 <= float(r["E_c"]) < 10 and 0 <= float(r["E_g"]) < 20 and int(r["n_samples"]) >= 4
        # a tolerance only adds pairs, and grains resting on each other (triangles one thickness apart)
        # add many (measured: 0.34 -> 0.63 for type 1, 0.02 -> 0.31 for type 4)
        assert float(r["E_c_touch"]) > 1.5 * float(r["E_c"]) and float(r["E_g_touch"]) >= float(r["E_g"])
        # 5 g of acrylic grains in a container 5 grain diameters wide
        spec_mass = float(r["mass_g"]) / int(r["n_grains"])
        assert 0.02 < spec_mass < 0.3  # grams per grain: 0.042 (type 1) to 0.10 (type 4)
    with open(out / "entanglement_time.csv") as f:
        series = list(csv.DictReader(f))
    assert {s["n_corners"] for s in series} == {"1", "4"} and all(float(s["t"]) >= 0 for s in series)
    assert (out / "entanglement.png").stat().st_size > 1000 and _open_figures() <= figs


def test_entanglement_replica_without_samples_counts_its_final_pile(monkeypatch, tmp_path):
    """A vibration shorter than the sampling interval leaves no samples: the replica's E_c and E_g
    are then the final pile's (counted once), and no time series is written."""
    from types import SimpleNamespace

    from tangle_gym.experiments import entanglement
    from tangle_gym.geometry import count_entanglements
    from tangle_gym.world.health import HealthReport

    rng = np.random.default_rng(0)
    polylines = [np.cumsum(rng.normal(0, 0.005, (4, 3)), axis=0) + rng.uniform(0, 0.02, 3) for _ in range(60)]
    fake = SimpleNamespace(samples=[], polylines=polylines, health=HealthReport(), sim_time=0.1, wall_time=0.1)
    monkeypatch.setattr(entanglement, "pour_and_vibrate", lambda *a, **k: fake)
    row = entanglement.replica(4, 1, 0, 0, "fast", 0.05, out_dir=tmp_path)
    e = count_entanglements(polylines)
    assert e.E_c > 0 and row["n_samples"] == 0
    assert row["E_c"] == row["E_c_final"] == round(e.E_c, 4) and row["E_g"] == row["E_g_final"] == round(e.E_g, 4)
    assert not (tmp_path / "entanglement_time.csv").exists()


def test_escape_r2_and_quick_mode_outputs(tmp_path):
    from tangle_gym.experiments import escape

    t = np.linspace(0, 10, 101)
    assert escape.linear_r2(t, 3 * t + 1) == pytest.approx(1.0)
    assert escape.linear_r2(t, np.minimum(t, 1.0)) < 0.5  # a burst that stops is not a constant rate
    assert escape.linear_r2(t, np.zeros_like(t)) == 0.0
    out = tmp_path / "esc"
    figs = _open_figures()
    assert escape.main(["--quick", "--replicas", "1", "--preset", "fast", "--types", "0", "4", "--ratios", "2", "3",
                        "--out", str(out)]) == 0
    with open(out / "escape.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and set(escape.TASK_FIELDS + escape.RESULT_FIELDS) <= set(rows[0])
    assert {r["config_key"] for r in rows} == {default_config("fast").settle_key()}
    for r in rows:
        assert 0 <= int(r["n_escaped"]) <= int(r["n_grains"]) and 0 < float(r["packing_fraction"]) < 0.8
        assert float(r["flux"]) == pytest.approx(4 * float(r["escape_rate"]) / (np.pi * float(r["d_h_mm"]) ** 2),
                                                 rel=1e-3, abs=1e-6)
    with open(out / "escape_time.csv") as f:
        series = list(csv.DictReader(f))
    n = [int(s["n_escaped"]) for s in series if s["n_corners"] == "0" and s["d_h_over_d_g"] == "3.0"]
    assert n == sorted(n) and n[0] == 0  # escaped grains only accumulate (they cannot climb back)
    assert (out / "escape.png").stat().st_size > 1000 and _open_figures() <= figs


def test_granular_experiments_pour_in_batches_by_default(tmp_path, monkeypatch):
    """The pour is a task column: 0.1 m batches by default, ``--pour-batch-drop none`` the
    all-at-once pour of earlier results, bad values refused by the command line; the replica hands
    it to the world; time series are matched to their replicas by every shared task column."""
    import argparse

    from tangle_gym.experiments import entanglement, escape, packing
    from tangle_gym.experiments.runner import append_rows, pour_batch_drop, same_runs

    a = argparse.Namespace(quick=True, replicas=1, seed=0, preset="fast", sweeps=["types"], types=[4],
                           pour_batch_drop=0.1)
    assert [t["pour_batch_drop"] for t in packing.plan(a)] == [0.1]
    assert pour_batch_drop("none") is None and pour_batch_drop("") is None and pour_batch_drop("0.05") == 0.05
    for bad in ("0", "-1", "nan", "inf", "high"):
        with pytest.raises(ValueError, match="pour_batch_drop"):
            pour_batch_drop(bad)
        with pytest.raises(SystemExit):
            escape.main(["--quick", "--pour-batch-drop", bad, "--out", str(tmp_path / "bad")])
    assert not (tmp_path / "bad" / "escape.csv").exists()

    seen = []

    class Stop(Exception):
        pass

    def capture(*args, **kw):
        seen.append(kw["pour_batch_drop"])
        raise Stop

    monkeypatch.setattr(packing, "pour_and_vibrate", capture)
    monkeypatch.setattr(entanglement, "pour_and_vibrate", capture)
    monkeypatch.setattr(escape, "hourglass_escape", capture)
    for main, extra in ((packing.main, ["--sweeps", "types", "--types", "4"]), (entanglement.main, ["--types", "4"]),
                        (escape.main, ["--types", "4", "--ratios", "3"])):
        for flag, want in (([], 0.1), (["--pour-batch-drop", "none"], None), (["--pour-batch-drop", "0.05"], 0.05)):
            with pytest.raises(Stop):
                main(["--quick", "--replicas", "1", "--preset", "fast", "--out", str(tmp_path / "x"), *extra, *flag])
            assert seen[-1] == want
    assert len(seen) == 9

    series = [dict(n_corners="4", replica="0", pour_batch_drop=p, t="0.1") for p in ("0.1", "none")]
    assert same_runs(series, [dict(n_corners="4", replica="0", pour_batch_drop="0.1")],
                     ["n_corners", "replica", "pour_batch_drop"]) == series[:1]
    # a replica killed between its series and its results row appended its series twice on resume
    twice = [dict(n_corners="4", replica="0", t=t, _file="a") for t in ("0.1", "0.2", "0.1", "0.2")]
    assert same_runs(twice, [dict(n_corners="4", replica="0")], ["n_corners", "replica"]) == twice[:2]
    # a time series of other columns (an older version) is refused, not appended to
    append_rows(tmp_path / "ts.csv", ["n_corners", "t"], [dict(n_corners=4, t=0.1)])
    with pytest.raises(ValueError, match="columns"):
        append_rows(tmp_path / "ts.csv", ["n_corners", "pour_batch_drop", "t"], [dict(n_corners=4, pour_batch_drop=0.1, t=0.1)])


def test_entanglement_report_merges_slices_with_their_time_series(tmp_path, monkeypatch, capsys):
    """``--report-only --merge`` for the time-series experiments: each slice's series is read from
    beside its CSV, and a replica found in two slices is plotted once (from the first)."""
    import shutil

    from tangle_gym.experiments import entanglement

    base = ["--quick", "--replicas", "1", "--preset", "fast"]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert entanglement.main(base + ["--types", "1", "--out", str(a)]) == 0
    assert entanglement.main(base + ["--types", "4", "--out", str(b)]) == 0
    shutil.copytree(a, c)  # the type-1 replica again, in a third folder
    plotted = []
    monkeypatch.setattr(entanglement, "_plot", lambda rows, series, fits, path: plotted.append(series))
    capsys.readouterr()
    assert entanglement.main(base + ["--types", "1", "4", "--out", str(a), "--report-only", "--merge",
                                     str(b / "entanglement.csv"), str(c / "entanglement.csv")]) == 0
    assert "2 of 2 planned replicas" in capsys.readouterr().out
    series = plotted[-1]
    n = {k: sum(1 for s in series if s["n_corners"] == k) for k in ("1", "4")}
    with open(a / "entanglement_time.csv") as f:
        assert n["1"] == len(list(csv.DictReader(f))) and n["4"] > 0  # type 1 once, type 4 from b
    assert {s["_file"] for s in series} == {str(a / "entanglement_time.csv"), str(b / "entanglement_time.csv")}


GRID = ["--quick", "--replicas", "1", "--preset", "fast", "--target-types", "spiky", "--types", "0", "4",
        "--n-targets", "6", "--n-grains", "5", "10"]


def test_picking_grid_quick_local_resumes(tmp_path):
    from tangle_gym.experiments import picking_grid

    out = tmp_path / "grid"
    figs = _open_figures()
    assert picking_grid.main(GRID + ["--out", str(out)]) == 0
    with open(out / "picking_grid.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and set(picking_grid.TASK_FIELDS + picking_grid.RESULT_FIELDS) <= set(rows[0])
    for r in rows:
        assert 0 <= int(r["picked"]) <= int(r["n_targets"])
        assert float(r["picking_ratio"]) == pytest.approx(int(r["picked"]) / int(r["n_targets"]), abs=1e-5)  # CSV: 5 decimals
    t = picking_grid.trends(rows)
    assert set(t) >= {"N_c", "N_g", "N_t"}
    # a second run with one more replica only runs the missing episodes and keeps the first ones
    assert picking_grid.main(GRID[:2] + ["2"] + GRID[3:] + ["--out", str(out)]) == 0
    with open(out / "picking_grid.csv") as f:
        rows2 = list(csv.DictReader(f))
    assert len(rows2) == 8 and rows2[:4] == rows
    assert (out / "picking_grid.png").stat().st_size > 1000 and _open_figures() <= figs


def test_picking_grid_judges_its_piles_again_from_the_cache(tmp_path, capsys, monkeypatch):
    """With a pile cache the report judges the rows' piles as the cache holds them now: the rows
    on a pile flagged since they were written (e.g. a strand found threaded through the wall)
    are named and left out of the trends printed after the table; without a cache, nothing."""
    import json

    from tangle_gym.experiments import picking_grid
    from tangle_gym.world import World

    monkeypatch.delenv("TANGLE_GYM_CACHE", raising=False)
    out, cache = tmp_path / "grid", tmp_path / "cache"
    args = GRID[:2] + ["2"] + GRID[3:-1] + ["--out", str(out)]  # types 0 and 4, N_g = 5, piles 0 and 1
    assert picking_grid.main(args + ["--cache-dir", str(cache)]) == 0
    text = capsys.readouterr().out
    assert "piles judged now from the cache (2 piles, 0 not in the cache" in text and "flagged:" not in text
    rows = list(csv.DictReader(open(out / "picking_grid.csv")))
    assert picking_grid.report_judged(rows, "fast") is None and capsys.readouterr().out == ""  # no cache
    pile = World("fast", cache_dir=cache).cached_pile(1, "spiky", 6)
    path = cache / f"pile-{pile.key}.npz"
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    phases = json.loads(str(files["health"]))
    phases[-1]["targets_in_wall"] = 1
    files["health"] = np.array(json.dumps(phases))
    np.savez(path, **files)
    assert picking_grid.main(args + ["--cache-dir", str(cache), "--report-only"]) == 0
    text = capsys.readouterr().out
    on_1 = [r for r in rows if r["seed"] == "1"]
    assert f"flagged: spiky, N_t = 6, seed 1: 2 rows, {sum(int(r['healthy']) for r in on_1)} of them" in text
    kept = [r for r in rows if r["seed"] == "0" and int(r["healthy"])]
    assert f"trends over the {len(kept)} healthy rows on piles healthy now (of 4):" in text
    # each row names the pile it was picked from: the cached pile of its seed (types 0 and 4 share it)
    for r in rows:
        assert r["pile_sha"] == World("fast", cache_dir=cache).cached_pile(int(r["seed"]), "spiky", 6).fingerprint
    assert len({r["pile_sha"] for r in rows}) == 2
    assert picking_grid.judge_piles(rows, "fast", tmp_path / "empty") == (set(), {("spiky", 6, 0), ("spiky", 6, 1)})


def test_report_only_runs_nothing_and_merges_slices(tmp_path, capsys):
    """``--report-only`` reports the finished replicas of a plan and never runs the missing ones;
    ``--merge`` reports slices run into other folders with them (rows of other plans left out)."""
    from tangle_gym.experiments import picking_grid
    from tangle_gym.experiments.runner import finished_rows

    a, b = tmp_path / "a", tmp_path / "b"
    assert picking_grid.main(GRID[:-1] + ["--out", str(a)]) == 0  # N_g = 5: 2 episodes
    assert picking_grid.main(GRID[:-2] + ["10", "--out", str(b)]) == 0  # N_g = 10: 2 more
    before = (a / "picking_grid.csv").read_text()
    capsys.readouterr()
    # the plan of both slices, 2 replicas: 4 of 8 found, nothing run
    assert picking_grid.main(GRID[:2] + ["2"] + GRID[3:] + ["--out", str(a), "--report-only", "--merge",
                                                            str(b / "picking_grid.csv")]) == 0
    out = capsys.readouterr().out
    assert "4 of 8 planned replicas" in out and "4 not run" in out
    assert (a / "picking_grid.csv").read_text() == before
    assert "N_g=5:" in out and "N_g=10:" in out
    fields = picking_grid.TASK_FIELDS + picking_grid.RESULT_FIELDS
    tasks = picking_grid.plan(picking_grid.parser().parse_args(GRID[:-1]))
    rows, missing, foreign = finished_rows(tasks, [a / "picking_grid.csv", b / "picking_grid.csv"], fields)
    assert (len(rows), missing, foreign) == (2, 0, 2)
    with pytest.raises(SystemExit, match="nothing to report"):
        picking_grid.main(GRID + ["--out", str(tmp_path / "empty"), "--report-only"])
    with pytest.raises(SystemExit, match="--report-only"):
        picking_grid.main(GRID + ["--out", str(a), "--merge", str(b / "picking_grid.csv")])
    assert not (tmp_path / "empty" / "picking_grid.csv").exists()


def test_pairing_grid_rows_with_their_twins_of_other_physics(tmp_path, capsys):
    """``paired`` matches each row with the same task under another config_key and nothing else."""
    from tangle_gym.experiments import picking_grid as pg

    def row(key, ratio, replica=0, tt="spiky", ng=50):
        return dict(grain_type="4", target_type=tt, n_targets="50", n_grains=str(ng), replica=str(replica),
                    seed=str(replica), preset="default", config_key=key, picking_ratio=str(ratio))

    new = [row("new", 0.5, 0), row("new", 0.1, 1), row("new", 0.3, 0, tt="non-spiky", ng=100),
           row("new", 0.2, 2)]  # replica 2 has no twin
    old = [row("old", 0.2, 0), row("old", 0.1, 1), row("old", 0.4, 0, tt="non-spiky", ng=100),
           row("new", 0.9, 0), row("old", 0.0, 5)]  # a row of the same physics is not a twin
    res = pg.paired(new, old)
    n, m, h, flips = res["all"]
    assert n == 3 and m == pytest.approx((0.3 + 0.0 - 0.1) / 3) and np.isfinite(h) and flips == 1
    assert res["spiky"][:2] == (2, pytest.approx(0.15)) and res["non-spiky"][:2] == (1, pytest.approx(-0.1))
    assert set(res) == {"all", "spiky", "non-spiky", "N_t=50, N_g=50", "N_t=50, N_g=100"}
    assert np.isnan(res["non-spiky"][2])  # one pair: no interval
    # twins of two other physics are ambiguous unless one key is chosen
    older = old + [row("older", 0.0, 0)]
    with pytest.raises(ValueError, match="--pair-key"):
        pg.paired(new, older)
    assert pg.paired(new, older, pair_key="older")["all"][:2] == (1, pytest.approx(0.5))
    assert pg.paired(new, [row("new", 0.0, 0)]) == {}
    # from the command line, against a CSV of the grid's own columns
    fields = pg.TASK_FIELDS + pg.RESULT_FIELDS
    path = tmp_path / "old.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fields, extrasaction="ignore", restval="0")
        w.writeheader()
        w.writerows(old)
    res = pg.report_pairs(new, [path])
    assert res["all"][0] == 3 and "+0.067 +-" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no such results file"):
        pg.report_pairs(new, [tmp_path / "missing.csv"])
    with path.open("a", newline="") as f:  # a third physics in the CSV: ambiguous from the command line too
        csv.DictWriter(f, fields, extrasaction="ignore", restval="0").writerow(row("older", 0.0, 0))
    with pytest.raises(SystemExit, match="--pair-key"):
        pg.report_pairs(new, [path])
    assert pg.report_pairs(new, [path], pair_key="older")["all"][0] == 1
    # rows written before the on_pile column (every recorded grid CSV) pair too; other columns do not
    for cols, ok in ((pg.TASK_FIELDS + pg.OLD_RESULT_FIELDS, True), (pg.TASK_FIELDS + ["picked"], False)):
        legacy = tmp_path / "legacy.csv"
        with legacy.open("w", newline="") as f:
            w = csv.DictWriter(f, cols, extrasaction="ignore", restval="0")
            w.writeheader()
            w.writerows(old)
        if ok:
            assert "on_pile" not in cols and pg.report_pairs(new, [legacy])["all"][0] == 3
            # a report of such a CSV alone: its rows are of other physics, and it says so
            (tmp_path / "g_old").mkdir()
            legacy.rename(tmp_path / "g_old" / "picking_grid.csv")
            with pytest.raises(SystemExit, match="5 rows are of other plans or physics.*older version"):
                pg.main(GRID + ["--out", str(tmp_path / "g_old"), "--report-only"])
        else:
            with pytest.raises(ValueError, match="columns"):
                pg.report_pairs(new, [legacy])
    with pytest.raises(SystemExit):
        pg.main(GRID + ["--out", str(tmp_path / "g"), "--pair-key", "old"])  # --pair-key needs --pair-with


#: the grid's columns from session 35 (on_pile) to session 40 (pile_sha), spelled out
S35_COLUMNS = ["grain_type", "target_type", "n_targets", "n_grains", "replica", "seed", "preset", "config_key",
               "picked", "picking_ratio", "grains_lifted", "healthy", "problems", "sim_s", "wall_s", "on_pile"]


def test_pairing_tells_twins_on_one_pile_from_twins_on_two_poured_from_one_seed(tmp_path, capsys, monkeypatch):
    """Two rows of one task are one pile's only when their ``pile_sha`` agree.  Pairs are by seed;
    the report counts those on one pile, on two (the seed poured again elsewhere, or physics that
    change the pile) and not known (rows written before session 40), and gives the difference over
    the pairs on one pile when some are on two."""
    from tangle_gym.experiments import picking_grid as pg

    def row(key, ratio, replica, sha):
        r = dict(grain_type="4", target_type="spiky", n_targets="50", n_grains="50", replica=str(replica),
                 seed=str(replica), preset="default", config_key=key, picking_ratio=str(ratio))
        return r if sha is None else {**r, "pile_sha": sha}

    new = [row("new", 0.5, 0, "aa"), row("new", 0.4, 1, "bb"), row("new", 0.3, 2, "cc"), row("new", 0.3, 3, "dd")]
    old = [row("old", 0.2, 0, "aa"), row("old", 0.0, 1, "b2"), row("old", 0.1, 2, None), row("old", 0.2, 3, "dd")]
    twins = pg.twins
    assert [pg.same_pile(r, t) for r, t in twins(new, old)] == [True, False, None, True]
    assert pg.pile_counts(new, old) == {"same": 2, "other": 1, "unknown": 1}
    assert pg.paired(new, old)["all"][:2] == (4, pytest.approx((0.3 + 0.4 + 0.2 + 0.1) / 4))
    assert pg.paired(new, old, one_pile=True)["all"][:2] == (2, pytest.approx((0.3 + 0.1) / 2))
    assert pg.paired(new[1:3], old, one_pile=True) == {}
    # from the command line, with pile_sha in the CSV
    path = tmp_path / "s40.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, pg.TASK_FIELDS + pg.RESULT_FIELDS, extrasaction="ignore", restval="")
        w.writeheader()
        w.writerows(old)
    calls = []
    monkeypatch.setattr(pg, "twins", lambda *a, **k: calls.append(a) or twins(*a, **k))
    assert pg.report_pairs(new, [path])["all"][0] == 4
    assert len(calls) == 1  # one report matches the twins once, for every figure it prints
    out = capsys.readouterr().out
    assert "all: +0.250 +-" in out and "2 pairs on one pile, 1 on two piles poured from one seed, 1 not known" in out
    assert "on one pile: +0.200 +-" in out and "(2 pairs))" in out
    # and in a CSV written before pile_sha: nothing known, nothing more said
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, S35_COLUMNS, extrasaction="ignore", restval="0")
        w.writeheader()
        w.writerows(old)
    assert pg.report_pairs(new, [path])["all"][0] == 4
    out = capsys.readouterr().out
    assert "0 pairs on one pile, 0 on two piles poured from one seed, 4 not known" in out and "on one pile:" not in out


def test_a_grid_csv_written_before_pile_sha_is_reported_and_never_appended_to(tmp_path, capsys):
    """The rows of sessions 35 to 40 (no ``pile_sha``) are this physics' rows: ``--report-only``
    reports them; a run refuses to append rows of other columns to them."""
    from tangle_gym.experiments import picking_grid as pg

    out = tmp_path / "grid"
    assert pg.main(GRID[:-1] + ["--out", str(out)]) == 0  # N_g = 5: 2 episodes
    path = out / "picking_grid.csv"
    rows = list(csv.DictReader(path.open()))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, S35_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    capsys.readouterr()
    assert pg.main(GRID[:-1] + ["--out", str(out), "--report-only"]) == 0
    assert "2 of 2 planned replicas found" in capsys.readouterr().out
    with pytest.raises(ValueError, match="has the columns"):
        pg.main(GRID + ["--out", str(out)])  # N_g = 10 would be appended


def test_picking_grid_on_a_local_ray_instance_matches_local(tmp_path):
    pytest.importorskip("ray", reason="the ray backend needs the 'distributed' extra")
    from tangle_gym.experiments import picking_grid

    args = GRID[:-1] + ["--out"]  # N_g = 5 only: 2 episodes
    assert picking_grid.main(args + [str(tmp_path / "local")]) == 0
    assert picking_grid.main(args + [str(tmp_path / "ray"), "--backend", "ray", "--workers", "2"]) == 0
    rows = {}
    for k in ("local", "ray"):
        with open(tmp_path / k / "picking_grid.csv") as f:
            rows[k] = sorted((r["grain_type"], r["n_grains"], r["picked"]) for r in csv.DictReader(f))
    assert rows["local"] == rows["ray"] and len(rows["ray"]) == 2  # same seeds, same picks


def test_confidence_intervals_match_scipy():
    from scipy import stats

    from tangle_gym.experiments.fitting import mean_ci, welch_diff

    rng = np.random.default_rng(1)
    x, ref = rng.normal(0.3, 0.1, 20), rng.normal(0.2, 0.2, 15)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert mean_ci(x) == pytest.approx((hi - lo) / 2)
    d, half = welch_diff(x, ref)
    ci = stats.ttest_ind(x, ref, equal_var=False).confidence_interval(0.95)
    assert d == pytest.approx(x.mean() - ref.mean()) and half == pytest.approx((ci.high - ci.low) / 2)
    assert welch_diff(np.ones(3), np.zeros(4)) == (1.0, 0.0) and np.isnan(mean_ci([1.0]))


def test_runner_never_reuses_replicas_of_other_physics(tmp_path):
    from tangle_gym.experiments.runner import checked_config, run_tasks

    calls = []

    def fn(x, config_key):
        calls.append((x, config_key))
        return {"y": 2 * x}

    out = tmp_path / "r.csv"
    fields = ["x", "config_key", "y"]
    tasks = [dict(x=1, config_key="aaa"), dict(x=2, config_key="aaa")]
    assert [r["y"] for r in run_tasks(fn, tasks, out, fields)] == ["2", "4"]
    assert [r["y"] for r in run_tasks(fn, tasks, out, fields)] == ["2", "4"] and len(calls) == 2  # resumed
    # the same replicas planned for other physics are run again, not taken from the CSV
    run_tasks(fn, [dict(x=1, config_key="bbb")], out, fields)
    assert calls[-1] == (1, "bbb") and len(calls) == 3
    # a CSV written with other columns (an older version) is refused, not appended to
    with pytest.raises(ValueError, match="columns"):
        run_tasks(fn, tasks, out, ["x", "y"])
    # a worker whose preset hashes differently from the planner's refuses the replica
    assert checked_config("fast", default_config("fast").key()).preset == "fast"
    with pytest.raises(RuntimeError, match="another version"):
        checked_config("fast", default_config("default").key())
    # the granular experiments carry the settle key, which the pick's physics cannot move
    fast = default_config("fast")
    assert fast.settle_key() != fast.key()
    assert checked_config("fast", fast.settle_key(), settled=True).preset == "fast"
    with pytest.raises(RuntimeError, match="another version"):
        checked_config("fast", fast.key(), settled=True)


def test_picking_grid_report_of_a_single_grain_count(tmp_path, capsys):
    """A slice with one N_g (e.g. the 50/50 column at the paper's 10 replicas) is plotted against
    N_c, and the trends it cannot measure say so instead of printing nan."""
    from tangle_gym.experiments.picking_grid import report

    rows = [dict(grain_type=c, target_type=tt, n_targets=50, n_grains=50, picking_ratio=0.1 * c + 0.01 * k)
            for tt in ("spiky", "non-spiky") for c in range(5) for k in range(3)]
    t = report(rows, tmp_path)
    out = capsys.readouterr().out
    assert t["N_c"] > 0.9 and "nan" not in out and "N_g: n/a" in out
    assert (tmp_path / "picking_grid.png").stat().st_size > 1000
    # whole-nest picks (90 % or more of the targets) are counted per cell, and only where there are any
    assert "whole]" not in out
    rows += [dict(grain_type=3, target_type="spiky", n_targets=50, n_grains=100, picking_ratio=x) for x in (0.02, 0.9, 1.0)]
    report(rows, tmp_path)
    out = capsys.readouterr().out
    assert "N_g=100: 0.640+-0.440 [2/3 whole]" in out and out.count("whole]") == 1


def test_granular_reports_repeat_their_fits_without_the_flagged_replicas(tmp_path, capsys):
    """A flagged replica (healthy 0) stays in the report of every replica, and is then named with
    its problem, and every table and fit is printed again without it; with none flagged, nothing
    more is printed."""
    from tangle_gym.experiments import escape
    from tangle_gym.experiments.runner import report_flagged

    def row(c, k, escaped, healthy=1, problems=""):
        return dict(n_corners=c, d_h_over_d_g=2.0, replica=k, r2=0.9, n_escaped=escaped, escape_rate=escaped / 10,
                    flux=escaped / 1e4, packing_fraction=0.4 - 0.08 * c, healthy=healthy, problems=problems)

    rows = [row(c, k, 800 * np.exp(-0.6 * c)) for c in range(5) for k in range(2)]

    seen = []

    def rep(good):
        seen.append([r["healthy"] for r in good])
        return escape.report(good, tmp_path, plot=False)

    assert report_flagged(rows, rep, ["n_corners", "replica"]) == [] and capsys.readouterr().out == ""
    rows[9] = row(4, 1, 700, healthy=0, problems="vibrate: penetration_exceeded (1.00: g49 / g76, geometric)")
    all_fit = rep(rows)["E.R."]
    capsys.readouterr()
    seen.clear()
    assert report_flagged(rows, rep, ["n_corners", "replica"]) == [rows[9]]
    assert seen == [[1] * 9]  # reported again over the healthy rows alone
    out = capsys.readouterr().out
    assert "1 of 10 replicas are flagged" in out
    assert "n_corners=4, replica=1: vibrate: penetration_exceeded (1.00: g49 / g76, geometric)" in out
    assert "over the 9 healthy replicas only" in out and "E.R. = a exp(b N_c)" in out
    good_fit = rep([r for r in rows if r["healthy"]])["E.R."]
    assert good_fit["b"] == pytest.approx(-0.6, abs=1e-6) and abs(all_fit["b"] + 0.6) > 0.05
    assert not (tmp_path / "escape.png").exists()  # plot=False draws nothing


def test_trend_intervals_resample_whole_piles():
    """The trends' intervals resample piles, not rows: every cell of a replica picks from one pile,
    so a pile effect must widen the interval of a difference between target types as the number
    of piles says, not as the number of rows; a real N_c trend stays clear of 0."""
    from tangle_gym.experiments.picking_grid import trend_intervals, trends

    rng = np.random.default_rng(1)
    rows = []
    for tt in ("spiky", "non-spiky"):
        for seed in range(10):
            pile = rng.normal(0.5, 0.3)  # this pile's ease of nesting; no target-type effect
            rows += [dict(grain_type=c, target_type=tt, n_targets=50, n_grains=ng, seed=seed,
                          picking_ratio=pile + 0.05 * c + rng.normal(0, 0.01)) for c in range(5) for ng in (50, 100)]
    t, ci = trends(rows), trend_intervals(rows, n_boot=400)
    lo, hi = ci["spiky - non-spiky at N_t=50"]
    assert lo < t["spiky - non-spiky at N_t=50"] < hi and lo < 0 < hi
    # 10 piles a type with a 0.3 spread between piles: 0.38 wide here; resampling rows, 0.13 (and 0 left out)
    assert hi - lo > 0.25
    lo, hi = ci["N_c"]
    assert 0 < lo < t["N_c"] < hi and "N_t" not in ci  # N_t does not vary: no interval
    assert trend_intervals(rows, n_boot=400) == ci  # deterministic


def test_bca_interval_matches_scipy_and_corrects_a_biased_bootstrap():
    """BCa of a skewed statistic agrees with scipy's BCa (same formula, other resamples), and
    differs from the percentile interval; where every draw lies on one side of the estimate it
    falls back to the percentile interval."""
    rng = np.random.default_rng(0)
    x = rng.exponential(1.0, 30)
    for stat in (np.mean, np.std):
        draws = np.array([stat(x[i]) for i in rng.integers(0, 30, size=(20000, 30))])
        jack = np.array([stat(np.delete(x, k)) for k in range(30)])
        lo, hi = bca_interval(draws, stat(x), jack)
        ref = stats.bootstrap((x,), stat, n_resamples=20000, method="BCa", random_state=1).confidence_interval
        assert lo == pytest.approx(ref.low, rel=0.02) and hi == pytest.approx(ref.high, rel=0.02)
        p_lo, p_hi = np.quantile(draws, [0.025, 0.975])
        assert lo - p_lo > 0.03 and hi - p_hi > 0.05  # right-skewed: BCa shifts both ends up
    d = np.linspace(1.0, 2.0, 101)
    assert bca_interval(d, 0.5, [0.4, 0.6]) == pytest.approx(tuple(np.quantile(d, [0.025, 0.975])))
    assert np.isnan(bca_interval([np.nan], 0.5, [0.4])).all()  # no finite draw: (nan, nan)
    # |a| <= 1/6; at its edge with an estimate above all but one of 100,000 draws (z0 = 4.3),
    # 1 - a (z0 + z) < 0 at the upper end, where the BCa map folds: the percentile interval
    d = np.linspace(0.0, 1.0, 100000)
    lo, hi = bca_interval(d, (d[-2] + d[-1]) / 2, [1.0] * 999 + [0.0])
    assert (lo, hi) == pytest.approx(tuple(np.quantile(d, [0.025, 0.975])))


def test_cell_mean_trends_are_the_rank_correlation_of_the_cells_mean_ratios():
    """Picks of none tie in the rows' ranks: a pile type that mostly lifts none at few targets and
    a little at many gives a positive rho of the picks with N_t even where the cells' mean ratio
    falls with N_t (the paper's bars); the cell-means trend is rho over the cells' means."""
    from tangle_gym.experiments.picking_grid import trend_intervals, trends

    rows = []
    for nt, ratios in ((50, [0.0] * 9 + [0.9]), (200, [0.02] * 10)):  # means 0.09 and 0.02
        for c in range(5):
            rows += [dict(grain_type=c, target_type="spiky", n_targets=nt, n_grains=50, seed=k,
                          picking_ratio=x + 0.001 * c) for k, x in enumerate(ratios)]
    t = trends(rows)
    assert t["N_t"] > 0.5 and t["N_t, cell means"] < -0.5
    keys = sorted({(x["grain_type"], x["n_targets"]) for x in rows})
    means = [np.mean([x["picking_ratio"] for x in rows if (x["grain_type"], x["n_targets"]) == k]) for k in keys]
    assert t["N_t, cell means"] == pytest.approx(stats.spearmanr([k[1] for k in keys], means)[0])
    assert t["N_c, cell means"] == pytest.approx(stats.spearmanr([k[0] for k in keys], means)[0])
    assert np.isnan(t["N_g, cell means"])  # N_g does not vary
    lo, hi = trend_intervals(rows, n_boot=200)["N_t, cell means"]
    assert lo <= t["N_t, cell means"] <= hi
    with pytest.raises(ValueError, match="method"):
        trend_intervals(rows, n_boot=10, method="student")


def test_bca_intervals_centre_a_trend_of_cell_means_that_resampling_pulls_towards_0():
    """Resampled piles make cell means noisier, which pulls a rank correlation of cell means
    towards 0: the percentile interval's centre then lies between the estimate and 0, and the BCa
    interval (the default) holds the estimate nearer its middle."""
    from tangle_gym.experiments.picking_grid import trend_intervals, trends

    rng = np.random.default_rng(3)
    rows = []
    for nt, base in ((50, 0.10), (100, 0.08), (150, 0.06), (200, 0.04)):
        for seed in range(10):
            pile = rng.exponential(base)  # skewed piles: most lift little, a few much
            rows += [dict(grain_type=c, target_type="spiky", n_targets=nt, n_grains=50, seed=seed,
                          picking_ratio=pile * (1 + 0.2 * c)) for c in range(5)]
    est = trends(rows)["N_t, cell means"]
    pct = trend_intervals(rows, n_boot=1000, method="percentile")["N_t, cell means"]
    bca = trend_intervals(rows, n_boot=1000)["N_t, cell means"]
    # the estimate is strongly negative; resampling draws it towards 0, so the percentile interval's
    # centre lies between the estimate and 0 (here -0.25 against -0.57; BCa's -0.41)
    def off_centre(lo, hi):
        return abs(est - (lo + hi) / 2) / (hi - lo)
    assert est < -0.5 and est < (pct[0] + pct[1]) / 2 < 0 and off_centre(*pct) > 0.25
    assert bca[0] < est < bca[1] and off_centre(*bca) < off_centre(*pct) - 0.1


def test_spiky_minus_non_spiky_compares_the_same_cells_on_a_partial_grid(tmp_path, capsys):
    """A grid stopped half way has run some cells for one target type only: the difference of the
    target types is taken over the cells both ran (cell means), never over raw means of different
    cells, and the report says the grid is partial. On a full grid it is the plain difference."""
    from tangle_gym.experiments.picking_grid import report, trends, unmatched_cells

    def rows_of(tt, grain_counts, shift=0.0):
        return [dict(grain_type=c, target_type=tt, n_targets=50, n_grains=ng, seed=k,
                     picking_ratio=0.1 * c + 0.002 * ng + shift + 0.01 * k) for ng in grain_counts for c in range(5)
                for k in range(3)]

    # no target-type effect; spiky has also run N_g = 100, which picks more
    partial = rows_of("spiky", (50, 100)) + rows_of("non-spiky", (50,))
    assert trends(partial)["spiky - non-spiky at N_t=50"] == pytest.approx(0.0, abs=1e-12)  # raw means: +0.05
    assert unmatched_cells(partial) == {50: (5, 10)}
    report(partial, tmp_path)
    assert "partial grid at N_t=50: both target types ran 5 of its 10 (N_c, N_g) cells" in capsys.readouterr().out
    full = rows_of("spiky", (50, 100), shift=0.03) + rows_of("non-spiky", (50, 100))
    r = np.array([x["picking_ratio"] for x in full])
    sp = np.array([x["target_type"] == "spiky" for x in full])
    assert trends(full)["spiky - non-spiky at N_t=50"] == pytest.approx(r[sp].mean() - r[~sp].mean()) == pytest.approx(0.03)
    assert unmatched_cells(full) == {} and unmatched_cells(rows_of("spiky", (50, 100))) == {}  # one type alone: not partial
    report(full, tmp_path)
    assert "partial grid" not in capsys.readouterr().out


def test_picking_grid_plot_puts_every_panel_on_the_grids_grain_axis(tmp_path):
    """A panel whose N_t has run only some grain counts still spans the grid's N_g axis (with one
    grain count it was scaled to that single point)."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from tangle_gym.experiments.picking_grid import _plot

    rows = [dict(target_type="spiky", n_targets=nt, n_grains=ng, grain_type=c, picking_ratio=0.1 * c)
            for nt, ngs in ((50, (50, 100, 150)), (150, (50,))) for ng in ngs for c in (0, 4)]
    fig = _plot(rows, tmp_path / "grid.png")
    try:
        assert (tmp_path / "grid.png").exists() and len(fig.axes) == 2
        for ax in fig.axes:
            assert list(ax.get_xticks()) == [50, 100, 150]
            lo, hi = ax.get_xlim()
            assert lo < 50 and hi > 150
    finally:
        plt.close(fig)


def test_picking_grid_plot_labels_each_rows_y_axis_once(tmp_path):
    """The first column carries the y labels: the top row's says what the bars are, the other
    rows' the plain quantity; the other columns share the y axis and have none."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from tangle_gym.experiments.picking_grid import _plot

    rows = [dict(target_type=tt, n_targets=nt, n_grains=ng, grain_type=c, picking_ratio=0.1 * c)
            for tt in ("spiky", "non-spiky") for nt in (50, 100) for ng in (50, 100) for c in (0, 4)]
    fig = _plot(rows, tmp_path / "grid.png")
    try:
        labels = [ax.get_ylabel() for ax in fig.axes]  # row by row: non-spiky first (sorted)
        assert labels == ["Pick / N_t (mean, std cut to [0, 1])", "", "Pick / N_t", ""]
    finally:
        plt.close(fig)


def test_picking_grid_plot_cuts_the_error_bars_to_the_ratios_range(tmp_path):
    """A cell of mostly zeros and one large pick has a std above its mean: its lower bar stops at
    0 (a picking ratio is never negative), its upper bar is the whole std; a cell of whole nests
    and one small pick has its upper bar stop at 1."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from tangle_gym.experiments.picking_grid import _plot

    for v, lo, hi in (((0.0, 0.0, 0.0, 0.8), 0.0, 0.2 + np.std((0, 0, 0, 0.8))),  # mean 0.2, std 0.346
                      ((1.0, 1.0, 1.0, 0.2), 0.8 - np.std((1, 1, 1, 0.2)), 1.0)):
        for ngs in ((50,), (50, 100)):  # the one-grain-count panel and the grid panel
            rows = [dict(target_type="spiky", n_targets=50, n_grains=ng, grain_type=4, picking_ratio=x)
                    for ng in ngs for x in v]
            fig = _plot(rows, tmp_path / "grid.png")
            try:
                ys = np.concatenate([np.asarray(seg)[:, 1] for c in fig.axes[0].containers
                                     for seg in c.lines[2][0].get_segments()])
                assert ys.min() == pytest.approx(lo) and ys.max() == pytest.approx(hi)
            finally:
                plt.close(fig)

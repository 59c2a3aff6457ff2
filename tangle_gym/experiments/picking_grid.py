"""Simulated picking grid (paper 2.2.1, Fig. 3B).

    python -m tangle_gym.experiments.picking_grid [--quick] [--replicas 10] [--seed 0] [--preset fast]
           [--backend local|ray] [--workers 2] [--cache-dir DIR] [--out results/picking_grid]

Grain type 0..4 x target type (spiky, non-spiky) x N_t in {50, 100, 150, 200} x N_g in
{50, 100, 150, 200}, ``--replicas`` replicas each (paper: 10, i.e. 1,600 episodes), the
scripted procedure otherwise (steel grains dropped 0.1 m above the pile, the magnet energised
on full contact, 0.1 s dwell).  Replica k uses pile seed ``seed + k`` (the same pile for every
grain type and count, so the comparison is paired) and pick seed ``seed + k``.  A strand is
picked by the presets' ``"clear"`` rule (``ProtocolConfig.pick_rule``: every link above the rim,
touching nothing of the pile); the ``on_pile`` column counts the strands above the rim left out
because they still touch it (session 35; the rows before it, counted by the rim alone, lack the
column and are reported as other physics).  The ``pile_sha`` column (session 40) is the settled
pile's fingerprint: the same seed poured on another machine may settle otherwise (session 35), and
``--pair-with`` counts the pairs on one pile and on two, and gives the difference over those on one.

Episodes spread over local worker processes (``--backend local``) or a Ray cluster
(``--backend ray``, the ``distributed`` extra; ``$RAY_ADDRESS`` selects the cluster); every
finished episode is appended to ``picking_grid.csv`` at once, so a stopped run resumes.
``--report-only`` runs nothing and reports the planned episodes already there (``--merge`` adds
the CSVs of other runs, e.g. slices of the grid run apart).  ``--pair-with CSV ...`` compares the
rows with their twins of other physics in those CSVs (the same task but another ``config_key``:
the same piles and seeds, e.g. the grid before a change of the pick physics) and prints the paired
differences with their 95 % intervals, overall, per target type and per (N_t, N_g).
``--quick``: types 0, 2, 4, N_t in {10, 20}, N_g in {10, 20}, 2 replicas.  Prints the mean and
std of Pick/N_t per cell and the paper's trends (higher N_c and more grains pick more, more
targets lower the ratio, spiky above non-spiky except at N_t = 50) as measured rank
correlations (of the picks, and of the cells' mean ratios, as the paper's bars show them), each
with a 95 % bootstrap interval (BCa) that resamples whole piles; writes
``picking_grid.png`` shaped like Fig. 3B.  With a pile cache (``--cache-dir`` or
``$TANGLE_GYM_CACHE``) it also judges the rows' piles again as the cache holds them now and
prints the trends without the unhealthy rows and the rows on piles flagged now.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from ..geometry import GrainSpec
from ..world import PickParams, World, default_config
from .fitting import bca_interval, mean_ci, pyplot, save_figure
from .runner import _check_header, add_report_only, checked_config, collect, read_rows, sources

#: config_key: a hash of the preset's physical constants (and the package version), so that a resumed
#: run never reuses replicas made with other physics
TASK_FIELDS = ["grain_type", "target_type", "n_targets", "n_grains", "replica", "seed", "preset", "config_key"]
#: on_pile: the strands left out of ``picked`` because they still touch the pile (every link above
#: the rim: the old ``"rim"`` rule counted them; ``PickResult.n_on_pile``); added in session 35
#: pile_sha: the settled pile's ``Pile.fingerprint`` (a hash of its state), so that rows of two runs
#: can be told to be on the same pile or on look-alikes poured again elsewhere (session 40)
RESULT_FIELDS = ["picked", "picking_ratio", "grains_lifted", "healthy", "problems", "sim_s", "wall_s", "on_pile",
                 "pile_sha"]
#: the columns of the rows written before ``on_pile`` (every grid CSV before session 35) and before
#: ``pile_sha`` (sessions 35 to 40): read by reports and ``--pair-with``, never appended to
OLD_RESULT_FIELDS = RESULT_FIELDS[:-2]
OLDER_COLUMNS = [TASK_FIELDS + OLD_RESULT_FIELDS, TASK_FIELDS + RESULT_FIELDS[:-1]]
_WORLDS: dict = {}


def grid_pick_params(grain_type: int, n_grains: int) -> PickParams:
    """The scripted pick of every grid episode: ``n_grains`` steel grains of ``grain_type`` dropped
    0.1 m above the pile, the magnet energised on full contact, 0.1 s dwell."""
    return PickParams(GrainSpec(int(grain_type), material="steel"), grain_count=int(n_grains),
                      drop_height=0.1, energise_delay=0.0, dwell=0.1)


def replica(grain_type, target_type, n_targets, n_grains, replica, seed, preset, config_key=None,
            cache_dir=None) -> dict:
    """One pick; worlds (and their pile caches) are kept per worker process."""
    cfg = checked_config(preset, config_key, target_type=target_type)
    key = (preset, cache_dir)
    if key not in _WORLDS:
        _WORLDS[key] = World(cfg, cache_dir=cache_dir)
    w = _WORLDS[key]
    pile = w.pile(int(seed), target_type, int(n_targets))
    r = w.pick(pile, grid_pick_params(grain_type, n_grains), seed=int(seed))
    return dict(picked=r.n_picked, picking_ratio=round(r.picking_ratio, 5), grains_lifted=r.grains_lifted,
                healthy=int(r.health.ok and pile.health.ok), problems="; ".join(pile.health.problems + r.health.problems),
                sim_s=round(r.sim_time, 3), wall_s=round(r.wall_time, 2), on_pile=r.n_on_pile,
                pile_sha=pile.fingerprint)


def plan(a) -> list[dict]:
    if a.quick:
        types, nts, ngs, reps = [0, 2, 4], [10, 20], [10, 20], min(a.replicas, 2)
    else:
        types, nts, ngs, reps = [0, 1, 2, 3, 4], [50, 100, 150, 200], [50, 100, 150, 200], a.replicas
    types, nts, ngs = a.types or types, a.n_targets or nts, a.n_grains or ngs
    cfg = default_config(a.preset)
    return [dict(grain_type=c, target_type=tt, n_targets=nt, n_grains=ng, replica=k, seed=a.seed + k, preset=a.preset,
                 config_key=cfg.key(target_type=tt))
            for tt in a.target_types for nt in nts for ng in ngs for c in types for k in range(reps)]


_FACTORS = (("grain_type", "N_c"), ("n_grains", "N_g"), ("n_targets", "N_t"))


def _columns(rows):
    """The columns :func:`trends` reads, as arrays: ratio, {factor name: values}, spiky and
    non-spiky masks, each row's (N_c, N_g) cell as an integer code, and each row's whole cell
    (target type, N_c, N_g, N_t) as an integer code."""
    tt = np.array([x["target_type"] for x in rows])
    factors = {name: np.array([float(x[k]) for x in rows]) for k, name in _FACTORS}
    _, cell = np.unique(np.stack([factors["N_c"], factors["N_g"]], axis=1), axis=0, return_inverse=True)
    _, whole = np.unique(np.stack([tt == "spiky", factors["N_c"], factors["N_g"], factors["N_t"]], axis=1), axis=0,
                         return_inverse=True)
    return (np.array([float(x["picking_ratio"]) for x in rows]), factors, tt == "spiky", tt == "non-spiky",
            np.asarray(cell).ravel(), np.asarray(whole).ravel())


def _cell_sums(cell, mask, weights=None):
    """Per (N_c, N_g) cell code: the rows in ``mask`` (or the sum of their ``weights``)."""
    return np.bincount(cell[mask], weights=None if weights is None else weights[mask],
                       minlength=int(cell.max()) + 1 if cell.size else 0)


def _rho(v, r) -> float:
    """Spearman's rho of ``r`` with ``v``; nan where either does not vary."""
    return stats.spearmanr(v, r)[0] if len(v) > 1 and np.ptp(v) > 0 and np.ptp(r) > 0 else float("nan")


def _trends_of(r, factors, spiky, non_spiky, cell, whole) -> dict:
    """:func:`trends` of columns (:func:`_columns`)."""
    out = {name: _rho(v, r) for name, v in factors.items()}
    # the same of the cells' mean ratios, as the paper's bars show them: a row's rank counts every
    # pick of none as a tie, and a pile type that mostly lifts none (spiky at small N_t) sways it
    n_whole = np.bincount(whole)
    ran = n_whole > 0
    means = np.bincount(whole, weights=r)[ran] / n_whole[ran]
    for name, v in factors.items():
        out[f"{name}, cell means"] = _rho(np.bincount(whole, weights=v)[ran] / n_whole[ran], means)
    nt = factors["N_t"]
    for n in np.unique(nt):
        sp, ns = (nt == n) & spiky, (nt == n) & non_spiky
        n_sp, n_ns = _cell_sums(cell, sp), _cell_sums(cell, ns)
        both = (n_sp > 0) & (n_ns > 0)
        if both.any():
            mean_sp = _cell_sums(cell, sp, r)[both] / n_sp[both]
            mean_ns = _cell_sums(cell, ns, r)[both] / n_ns[both]
            out[f"spiky - non-spiky at N_t={int(n)}"] = float(np.mean(mean_sp - mean_ns))
    return out


def trends(rows) -> dict:
    """Spearman rank correlations of the picking ratio with N_c, N_g and N_t, over all rows (keys
    ``"N_c"`` ...) and over the mean ratios of the cells (target type, N_c, N_g, N_t) that ran
    (``"N_c, cell means"`` ...: the trend as the paper's bars of cell means show it, which picks of
    none, tied in the rows' ranks, do not sway), and the spiky minus non-spiky difference per N_t:
    the mean over the (N_c, N_g) cells that both target types ran of the difference of their cell
    means (on a grid with equal replicas a cell, the difference of the two means; on a partial
    grid it compares like with like, where the raw means would compare different cells)."""
    return _trends_of(*_columns(rows))


def unmatched_cells(rows) -> dict:
    """{N_t: (cells both target types ran, cells either ran)} for each N_t where both target types
    ran but not the same (N_c, N_g) cells: its spiky minus non-spiky difference covers only part
    of its cells, and the pooled trends mix cells that one target type has not run."""
    _, factors, spiky, non_spiky, cell, _ = _columns(rows)
    out = {}
    for n in np.unique(factors["N_t"]):
        m = factors["N_t"] == n
        a, b = _cell_sums(cell, m & spiky) > 0, _cell_sums(cell, m & non_spiky) > 0
        if a.any() and b.any() and (a & b).sum() < (a | b).sum():  # a one-type run is not partial
            out[int(n)] = (int((a & b).sum()), int((a | b).sum()))
    return out


def trend_intervals(rows, n_boot: int = 1000, seed: int = 0, level: float = 0.95, method: str = "bca") -> dict:
    """Bootstrap intervals of :func:`trends`, resampling whole piles.

    Every grain type and count of a replica picks from the same settled pile (``seed``), so rows
    are not independent: a pile that nests easily lifts much in every cell.  Each resample draws,
    within every (target type, N_t), as many piles as there are, with replacement, and keeps all
    their rows; rows without a ``seed`` are their own pile.  ``method``: ``"bca"`` (bias-corrected
    and accelerated, :func:`~tangle_gym.experiments.fitting.bca_interval`, its acceleration from
    leaving out one pile at a time; the default since session 29) or ``"percentile"``.  A cell
    mean over resampled piles is noisier than over the piles as drawn, which pulls a rank
    correlation of cell means towards 0; the percentile interval then sits lopsided about the
    estimate, and BCa corrects that bias.  Returns {name: (low, high)} for the names of
    :func:`trends` that are finite on ``rows``; deterministic for a given ``seed``.
    """
    if method not in ("bca", "percentile"):
        raise ValueError(f"method must be 'bca' or 'percentile', got {method!r}")
    r, factors, spiky, non_spiky, cell, whole = _columns(rows)
    point = _trends_of(r, factors, spiky, non_spiky, cell, whole)
    names = [k for k, v in point.items() if np.isfinite(v)]
    if not names or n_boot < 1:
        return {}
    piles: dict = {}
    for i, x in enumerate(rows):
        pile = (x["target_type"], int(x["n_targets"]), x.get("seed", f"row {i}"))
        piles.setdefault(pile, []).append(i)
    strata: dict = {}
    for pile, idx in piles.items():
        strata.setdefault(pile[:2], []).append(np.array(idx))

    def of(idx):
        return _trends_of(r[idx], {k: v[idx] for k, v in factors.items()}, spiky[idx], non_spiky[idx], cell[idx],
                          whole[idx])

    rng = np.random.default_rng(seed)
    draws = {k: np.full(n_boot, np.nan) for k in names}
    for b in range(n_boot):
        t = of(np.concatenate([st[j] for st in strata.values() for j in rng.integers(len(st), size=len(st))]))
        for k in names:
            draws[k][b] = t.get(k, np.nan)
    if method == "percentile":
        q = 100 * (1 - level) / 2
        return {k: (float(np.nanpercentile(d, q)), float(np.nanpercentile(d, 100 - q)))
                for k, d in draws.items() if np.isfinite(d).any()}
    every = np.arange(len(rows))
    members = [np.array(idx) for idx in piles.values()]
    jack = {k: np.full(len(members), np.nan) for k in names}
    for j, idx in enumerate(members):
        t = of(np.setdiff1d(every, idx))
        for k in names:
            jack[k][j] = t.get(k, np.nan)
    return {k: bca_interval(d, point[k], jack[k], level) for k, d in draws.items() if np.isfinite(d).any()}


def _print_trends(rows, t: dict):
    """One line a trend, with its 95 % interval over piles (:func:`trend_intervals`)."""
    ci = trend_intervals(rows)
    partial = unmatched_cells(rows)
    for k, v in t.items():
        if not np.isfinite(v):
            if not k.endswith("cell means"):  # said once, of the rows
                print(f"  {k}: n/a (the factor or the ratio does not vary here)")
        else:
            print(f"  {k}: {v:+.3f}" + (f"  (95 % BCa interval over piles: {ci[k][0]:+.3f} to {ci[k][1]:+.3f})"
                                        if k in ci else ""))
    for nt, (both, either) in partial.items():
        print(f"  (partial grid at N_t={nt}: both target types ran {both} of its {either} (N_c, N_g) cells; "
              f"spiky - non-spiky covers those {both}, and the pooled trends mix cells one type has not run)")


#: a pick of at least this share of the targets lifted the whole nest (non-spiky piles are bimodal:
#: almost nothing or nearly all of it; docs/reproduction.md, section 4)
WHOLE_NEST = 0.9


def report(rows, out: Path):
    print(f"\nPick / N_t, mean +- std over replicas [k/n whole: k of the n picks lifted {WHOLE_NEST:.0%} or more]")
    for tt in sorted({r["target_type"] for r in rows}):
        for nt in sorted({int(r["n_targets"]) for r in rows}):
            print(f"  {tt}, N_t = {nt}:")
            for c in sorted({int(r["grain_type"]) for r in rows}):
                cells = []
                for ng in sorted({int(r["n_grains"]) for r in rows}):
                    v = [float(r["picking_ratio"]) for r in rows if r["target_type"] == tt and int(r["n_targets"]) == nt
                         and int(r["grain_type"]) == c and int(r["n_grains"]) == ng]
                    if v:
                        whole = sum(x >= WHOLE_NEST for x in v)
                        cells.append(f"N_g={ng}: {np.mean(v):.3f}+-{np.std(v):.3f}"
                                     + (f" [{whole}/{len(v)} whole]" if whole else ""))
                print(f"    type {c}: " + ("  ".join(cells) or "not run"))
    t = trends(rows)
    print("\npaper's trends, as measured here (Spearman rho of the ratio with each factor, over the picks and "
          "over the cells' mean ratios; paper: N_c > 0, N_g > 0, N_t < 0; spiky above non-spiky except at N_t = 50):")
    _print_trends(rows, t)
    _plot(rows, out / "picking_grid.png")
    return t


def judge_piles(rows, preset: str, cache_dir=None):
    """Judge the rows' settled piles again, as the cache holds them now (a pile file written
    before a health check existed is judged on load: strands through the wall, session 14).

    Returns ``(flagged, unknown)``: sets of ``(target_type, n_targets, seed)`` of the piles flagged
    now and of those the cache does not hold (not judged; nothing is simulated), or None without
    a cache (neither ``cache_dir`` nor ``$TANGLE_GYM_CACHE``).  A row's ``healthy`` is its pile's
    and pick's health when the row was written."""
    piles = {(r["target_type"], int(r["n_targets"]), int(r["seed"])) for r in rows}
    return World(default_config(preset), cache_dir=cache_dir).judge_cached(sorted(piles))


def report_judged(rows, preset: str, cache_dir=None):
    """Print the piles flagged now (:func:`judge_piles`) and the trends over the healthy rows on
    piles healthy now; returns those trends (None without a cache)."""
    judged = judge_piles(rows, preset, cache_dir)
    if judged is None:
        return None
    flagged, unknown = judged

    def pile(r):
        return r["target_type"], int(r["n_targets"]), int(r["seed"])

    print(f"\npiles judged now from the cache ({len({pile(r) for r in rows})} piles, {len(unknown)} not in the cache, "
          f"not judged):")
    for tt, nt, seed in sorted(flagged):
        on = [r for r in rows if pile(r) == (tt, nt, seed)]
        print(f"  flagged: {tt}, N_t = {nt}, seed {seed}: {len(on)} rows, {sum(int(r['healthy']) for r in on)} of them "
              f"written as healthy")
    kept = [r for r in rows if int(r["healthy"]) and pile(r) not in flagged]
    print(f"trends over the {len(kept)} healthy rows on piles healthy now (of {len(rows)}):")
    t = trends(kept)
    _print_trends(kept, t)
    return t


#: the task columns that make two rows twins (everything but the physics' ``config_key``)
PAIR_FIELDS = ["grain_type", "target_type", "n_targets", "n_grains", "replica", "seed", "preset"]
#: a pair whose ratios differ by more than this is counted as a flip (bimodal picks)
PAIR_FLIP = 0.2


def twins(rows, others, pair_key: str | None = None) -> list[tuple[dict, dict]]:
    """Each row of ``rows`` with its twin in ``others``, as ``(row, twin)``: the same
    :data:`PAIR_FIELDS`, another ``config_key`` (the same pile seed and pick seed under other
    physics).  ``pair_key`` keeps only the twins of that ``config_key``; without it a row with twins
    of two or more other keys is an error (ambiguous).  Rows without a twin are left out."""
    def task(r):
        return tuple(str(r[k]) for k in PAIR_FIELDS)

    found: dict = {}
    for o in others:
        if pair_key is not None and o["config_key"] != pair_key:
            continue
        found.setdefault(task(o), {})[o["config_key"]] = o
    out = []
    for r in rows:
        t = {k: v for k, v in found.get(task(r), {}).items() if k != r["config_key"]}
        if len(t) > 1:
            raise ValueError(f"row {task(r)} has twins of {len(t)} other physics ({', '.join(sorted(t))}): "
                             "choose one with --pair-key")
        if t:
            out.append((r, next(iter(t.values()))))
    return out


def same_pile(row: dict, twin: dict) -> bool | None:
    """Whether two rows were picked from one settled pile, by their ``pile_sha``: None when either
    lacks it (rows written before session 40 do: then only the seeds are known to match)."""
    a, b = str(row.get("pile_sha") or ""), str(twin.get("pile_sha") or "")
    return None if not a or not b else a == b


def paired(rows, others, pair_key: str | None = None, one_pile: bool = False) -> dict:
    """Paired differences of the picking ratio: each row of ``rows`` minus its twin in ``others``
    (:func:`twins`), paired by seed.  ``one_pile``: only the pairs whose ``pile_sha`` show one
    pile (:func:`same_pile`); the others compare two piles poured from one seed, which physics
    that change the pile do by design and another machine may do by its rounding (session 35).

    Returns {group: (n pairs, mean difference, 95 % half-width (t), pairs moved by more than
    :data:`PAIR_FLIP`)} for "all", each target type and each (N_t, N_g) cell present (groups
    without pairs are left out).
    """
    return paired_of(twins(rows, others, pair_key), one_pile)


def paired_of(matched: list[tuple[dict, dict]], one_pile: bool = False) -> dict:
    """:func:`paired` of pairs already matched by :func:`twins` (a report matches them once)."""
    pairs = [(r, float(r["picking_ratio"]) - float(t["picking_ratio"]))
             for r, t in matched if not one_pile or same_pile(r, t)]
    groups = {"all": pairs}
    for tt in sorted({r["target_type"] for r, _ in pairs}):
        groups[tt] = [p for p in pairs if p[0]["target_type"] == tt]
    for nt, ng in sorted({(int(r["n_targets"]), int(r["n_grains"])) for r, _ in pairs}):
        groups[f"N_t={nt}, N_g={ng}"] = [p for p in pairs if (int(p[0]["n_targets"]), int(p[0]["n_grains"])) == (nt, ng)]
    out = {}
    for name, ps in groups.items():
        if ps:
            d = np.array([x for _, x in ps])
            out[name] = (len(d), float(d.mean()), mean_ci(d), int(np.sum(np.abs(d) > PAIR_FLIP)))
    return out


def pile_counts(rows, others, pair_key: str | None = None) -> dict:
    """How many of the :func:`twins` are on one pile (``"same"``), on two (``"other"``) or not known
    (``"unknown"``: a row without ``pile_sha``), by :func:`same_pile`."""
    return pile_counts_of(twins(rows, others, pair_key))


def pile_counts_of(matched: list[tuple[dict, dict]]) -> dict:
    """:func:`pile_counts` of pairs already matched by :func:`twins`."""
    verdicts = [same_pile(r, t) for r, t in matched]
    return {"same": verdicts.count(True), "other": verdicts.count(False), "unknown": verdicts.count(None)}


def report_pairs(rows, csvs, pair_key: str | None = None) -> dict:
    """Print :func:`paired` against the rows of ``csvs``; return its result."""
    others = []
    for path in map(Path, csvs):
        if not path.exists():
            raise SystemExit(f"--pair-with: {path}: no such results file")
        # the rows of other physics may be older ones, written before the on_pile or pile_sha column
        _check_header(path, TASK_FIELDS + RESULT_FIELDS, OLDER_COLUMNS)
        others += read_rows(path)
    try:
        matched = twins(rows, others, pair_key)
    except ValueError as e:  # twins of several physics: say so on the command line, no traceback
        raise SystemExit(f"--pair-with: {e}") from None
    res, piles = paired_of(matched), pile_counts_of(matched)
    one = paired_of(matched, one_pile=True).get("all") if piles["other"] else None
    if not res:
        print(f"\npaired: no row has a twin of other physics in {', '.join(map(str, csvs))}")
        return res
    keys = sorted({o["config_key"] for o in others} - {r["config_key"] for r in rows})
    print(f"\npaired with the same tasks of other physics ({', '.join(keys if pair_key is None else [pair_key])}"
          f" in {', '.join(map(str, csvs))}): these rows minus their twins, mean +- 95 % interval")
    for name, (n, m, h, flips) in res.items():
        print(f"  {name}: {m:+.3f} +- {h:.3f} ({n} pairs; {flips} moved by more than {PAIR_FLIP})")
    print(f"  piles, by pile_sha: {piles['same']} pairs on one pile, {piles['other']} on two piles poured from one "
          f"seed, {piles['unknown']} not known (a row without pile_sha)")
    if piles["other"]:
        print("  (two piles of one seed: physics that change the pile, or a machine that rounds otherwise; "
              + ("on one pile: " + f"{one[1]:+.3f} +- {one[2]:.3f} ({one[0]} pairs))" if one else "no pair on one pile)"))
    return res


def _bars(mean, std):
    """Error bars of mean +- std cut to [0, 1], the range of a picking ratio: a cell of mostly zeros
    with one whole-nest pick has a std above its mean (and one of whole nests, below 1 - mean)."""
    mean, std = np.asarray(mean, float), np.asarray(std, float)
    return np.stack([np.minimum(std, mean), np.minimum(std, 1 - mean)])


def _plot(rows, path):
    plt = pyplot()
    if plt is None:
        return
    tts = sorted({r["target_type"] for r in rows})
    nts = sorted({int(r["n_targets"]) for r in rows})
    fig, axes = plt.subplots(len(tts), len(nts), figsize=(3.2 * len(nts), 2.8 * len(tts)), squeeze=False,
                             sharey=True)
    ngs_all = sorted({int(r["n_grains"]) for r in rows})
    types = sorted({int(r["grain_type"]) for r in rows})

    for i, tt in enumerate(tts):
        for j, nt in enumerate(nts):
            ax = axes[i][j]
            if j == 0:  # the first column's y labels; the top row's says what the bars are
                ax.set_ylabel("Pick / N_t (mean, std cut to [0, 1])" if i == 0 else "Pick / N_t")
            if len(ngs_all) == 1:  # one grain count: the ratio against N_c, one marker per replica
                for c in types:
                    v = [float(r["picking_ratio"]) for r in rows if r["target_type"] == tt
                         and int(r["n_targets"]) == nt and int(r["grain_type"]) == c]
                    ax.plot(np.full(len(v), c) + np.linspace(-0.15, 0.15, len(v)), v, ".", color="0.6", ms=3)
                    if v:
                        ax.errorbar([c], [np.mean(v)], yerr=_bars([np.mean(v)], [np.std(v)]), fmt="o",
                                    color="C0", capsize=3)
                ax.set_title(f"{tt}, N_t = {nt}, N_g = {ngs_all[0]}", fontsize=8)
                ax.set_xlabel("grain type N_c (grey: replicas)", fontsize=8)
                ax.set_xticks(types)
                continue
            for c in types:
                m, s = [], []
                for ng in ngs_all:
                    v = [float(r["picking_ratio"]) for r in rows if r["target_type"] == tt
                         and int(r["n_targets"]) == nt and int(r["grain_type"]) == c and int(r["n_grains"]) == ng]
                    m.append(np.mean(v) if v else np.nan)
                    s.append(np.std(v) if v else np.nan)
                ax.errorbar(ngs_all, m, yerr=_bars(m, s), fmt="o-", ms=3, capsize=2, label=f"type {c}")
            ax.set_title(f"{tt}, N_t = {nt}", fontsize=8)
            pad = 0.1 * (ngs_all[-1] - ngs_all[0])  # every panel on the grid's N_g axis, a cell not run yet left empty
            ax.set_xlim(ngs_all[0] - pad, ngs_all[-1] + pad)
            ax.set_xticks(ngs_all)
            ax.set_xlabel("N_g", fontsize=8)
    if len(ngs_all) > 1:
        axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)
    return fig  # closed, still readable (the tests read its axes)


def parser() -> argparse.ArgumentParser:
    """The command line of the grid (``main``; ``plan`` takes its parsed arguments)."""
    ap = argparse.ArgumentParser(prog="tangle-gym picking-grid", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--replicas", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="fast", choices=["fast", "default", "reference"])
    ap.add_argument("--target-types", nargs="+", default=["spiky", "non-spiky"], choices=["spiky", "non-spiky"])
    ap.add_argument("--types", nargs="+", type=int, default=None, help="grain types (default 0..4; quick 0 2 4)")
    ap.add_argument("--n-targets", nargs="+", type=int, default=None, help="N_t values (default 50 100 150 200)")
    ap.add_argument("--n-grains", nargs="+", type=int, default=None, help="N_g values (default 50 100 150 200)")
    ap.add_argument("--backend", default="local", choices=["local", "ray"])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--cache-dir", default=None, help="shared on-disk pile cache (default $TANGLE_GYM_CACHE)")
    ap.add_argument("--out", default="results/picking_grid")
    add_report_only(ap, merge=True)
    ap.add_argument("--pair-with", nargs="+", default=[], metavar="CSV",
                    help="results CSVs of other physics: print each row minus its twin there (same task, "
                         "other config_key)")
    ap.add_argument("--pair-key", default=None, help="with --pair-with: only twins of this config_key")
    return ap


def main(argv=None) -> int:
    ap = parser()
    a = ap.parse_args(argv)
    if a.replicas < 1:
        ap.error("--replicas must be >= 1")
    if any(not 0 <= c <= 64 for c in a.types or []) or any(not 1 <= n <= 400 for n in a.n_targets or []) \
            or any(not 1 <= n <= 200 for n in a.n_grains or []):
        ap.error("grain types must be in 0..64, N_t in 1..400 and N_g in 1..200")
    if a.pair_key is not None and not a.pair_with:
        ap.error("--pair-key needs --pair-with")
    from functools import partial

    out = Path(a.out)
    rows = collect(a, partial(replica, cache_dir=a.cache_dir), plan(a), out / "picking_grid.csv",
                   TASK_FIELDS + RESULT_FIELDS, workers=a.workers, label="picking grid", backend=a.backend,
                   older=OLDER_COLUMNS)
    print(f"command: python -m tangle_gym.experiments.picking_grid {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"raw results: {sources(a, out / 'picking_grid.csv')} ({len(rows)} episodes, {sum(int(r['healthy']) for r in rows)} "
          f"healthy)")
    report(rows, out)
    report_judged(rows, a.preset, a.cache_dir)
    if a.pair_with:
        report_pairs(rows, a.pair_with, a.pair_key)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Resumable execution of experiment replicas over local worker processes or a Ray cluster.

Every finished replica is appended to the CSV at once, so a stopped run resumes where it
stopped; a replica is identified by its task key (the task dict's items).  Backends:

* ``local``: a ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` processes
  (``workers=1`` runs in this process);
* ``ray``: Ray tasks (the optional ``distributed`` extra).  ``ray.init`` connects to
  ``$RAY_ADDRESS`` when set (a cluster: ``ray start --head`` on one node, ``ray start
  --address=...`` on the others), else starts a local Ray instance with ``workers`` CPUs.
  Set ``TANGLE_GYM_CACHE`` to a shared folder so that workers share settled piles.

:func:`collect` is what the experiments' command lines call: ``run_tasks``, or with
``--report-only`` the planned rows already on disk (:func:`finished_rows`), nothing run.
"""
from __future__ import annotations

import csv
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

__all__ = ["run_tasks", "read_rows", "append_rows", "checked_config", "finished_rows", "add_report_only", "collect",
           "sources", "add_pour_option", "pour_batch_drop", "same_runs", "read_series", "POUR_BATCH_DROP", "run_key"]


def read_rows(path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def append_rows(path, fields, rows) -> None:
    """Append dict ``rows`` to the CSV at ``path`` (header written when the file is new; raises when
    the file has other columns, e.g. a time series of an older version)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _check_header(path, fields)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fields)
        if new:
            w.writeheader()
        w.writerows(rows)


def run_key(cfg, settled: bool = False, target_type: str | None = None) -> str:
    """The key a run's rows carry: ``cfg.key(target_type=...)`` for picks, ``cfg.settle_key()``
    for the granular experiments (``settled``), which no pick-only constant or pick physics can
    change."""
    return cfg.settle_key() if settled else cfg.key(target_type=target_type)


def checked_config(preset: str, config_key=None, settled: bool = False, target_type: str | None = None):
    """The preset's WorldConfig; raises when a replica was planned for other physics (``config_key``:
    its :func:`run_key`, a hash of the constants and the physics version), e.g. Ray workers
    running another version of tangle-gym than the process that planned the run."""
    from ..world import default_config

    cfg = default_config(preset)
    key = run_key(cfg, settled, target_type)
    if config_key is not None and str(config_key) != key:
        raise RuntimeError(f"replica planned for config {config_key}, but this worker's {preset!r} is "
                           f"{key}: the workers run another version of tangle-gym")
    return cfg


def _check_header(path: Path, fields, older=()) -> None:
    """Raise unless the CSV at ``path`` (if any) has the columns ``fields`` (or one of ``older``, a
    list of column lists: those older versions wrote, which a report can read but no run appends to)."""
    if path.exists() and path.stat().st_size:
        with path.open() as f:
            header = next(csv.reader(f), [])
        if header != list(fields) and all(header != list(o) for o in older or ()):
            raise ValueError(f"{path} has the columns {header}, this run writes {list(fields)} (an older version "
                             "of tangle-gym, or another experiment?): move it away or give another output folder")


def finished_rows(tasks: list[dict], csvs, fields: list[str], older=()) -> tuple[list[dict], int, int]:
    """The rows of ``tasks`` already in the CSVs ``csvs`` (the first CSV holding a task wins), in
    task order, without running anything (a report of finished work).  ``older``: the column lists
    of older versions' CSVs, read too (rows without a later column lack its key; rows of other
    physics are told by their ``config_key``).

    Returns (rows, the number of tasks no CSV holds, the number of CSV rows that belong to no
    task: other factors, or other physics by their ``config_key``).
    """
    found, foreign = {}, 0
    wanted = {_key(t) for t in tasks}
    for path in map(Path, csvs):
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such results file")
        _check_header(path, fields, older)
        for r in read_rows(path):
            k = _row_key(r, tasks)
            if k in wanted:
                found.setdefault(k, r)
            else:
                foreign += 1
    rows = [found[_key(t)] for t in tasks if _key(t) in found]
    return rows, len(tasks) - len(rows), foreign


def add_report_only(ap, merge: bool = False) -> None:
    """The ``--report-only`` option (and ``--merge`` for experiments whose report needs only the rows)."""
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: report the planned replicas already in the output folder's CSV")
    if merge:
        ap.add_argument("--merge", nargs="+", default=[], metavar="CSV",
                        help="with --report-only: more results CSVs of this experiment to report with it")


def collect(a, fn, tasks: list[dict], out_csv, fields: list[str], label: str, older=(), **run_kw) -> list[dict]:
    """``run_tasks`` or, with ``--report-only``, the finished rows only (see :func:`finished_rows`;
    ``older``: the column lists of older versions' CSVs, which a report reads);
    raises SystemExit with a message when a report finds nothing to report."""
    merge = list(getattr(a, "merge", []) or [])
    if merge and not a.report_only:
        raise SystemExit(f"{label}: --merge is for --report-only (a run resumes from its own CSV only)")
    if not a.report_only:
        return run_tasks(fn, tasks, out_csv, fields, label=label, **run_kw)
    csvs = _report_csvs(a, out_csv)
    rows, missing, foreign = finished_rows(tasks, csvs, fields, older)
    print(f"{label}: report only, {len(rows)} of {len(tasks)} planned replicas found in "
          f"{sources(a, out_csv) or 'no file'}; {missing} not run; {foreign} rows of other plans or physics "
          "left out")
    if not rows:
        why = (f"; its {foreign} rows are of other plans or physics (their config_key: e.g. rows of an older "
               "version of tangle-gym, which that version reports)") if foreign else ""
        raise SystemExit(f"{label}: nothing to report (no planned replica has been run{why})")
    return rows


#: the granular experiments' pour: batches that fall at most this far (m; ``--pour-batch-drop``)
POUR_BATCH_DROP = 0.1


def add_pour_option(ap) -> None:
    """The granular experiments' ``--pour-batch-drop`` option; parses to a task's value (a height in
    m, or the string 'none'; see :func:`pour_batch_drop`)."""
    import argparse

    def task_value(text):
        try:
            return pour_batch_drop(text) or "none"
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    ap.add_argument("--pour-batch-drop", type=task_value, default=POUR_BATCH_DROP, metavar="M",
                    help="pour the grains in batches that fall at most about this far "
                         f"(m; default {POUR_BATCH_DROP}), or "
                         "'none': all at once from a column that reaches metres in a narrow container "
                         "(every granular result before this option; docs/reproduction.md, section 1)")


def pour_batch_drop(value) -> float | None:
    """A task's ``pour_batch_drop`` (a positive height in m, or 'none' / '' / None: all at once) as
    ``pour_and_vibrate`` takes it; raises ValueError otherwise."""
    if value is None or str(value).strip().lower() in ("", "none"):
        return None
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not 0 < v < float("inf"):
        raise ValueError(f"pour_batch_drop must be a positive height (m) or 'none', got {value!r}")
    return v


def same_runs(series: list[dict], rows: list[dict], fields) -> list[dict]:
    """The time-series rows of ``series`` that belong to the replicas ``rows`` (equal ``fields``:
    a replica's task columns that its time series also carries), each replica's from the first
    file (series in ``series``' order) that has it, as :func:`finished_rows` takes rows, and each
    of its times (``t``) once: a replica killed after writing its series but before its results
    row runs again on resume and appends the same series a second time."""
    def key(r):
        return tuple(str(r.get(f, "")) for f in fields)

    wanted = {key(r) for r in rows}
    src, seen, out = {}, set(), []
    for s in series:
        k = key(s)
        if k not in wanted or src.setdefault(k, s.get("_file")) != s.get("_file"):
            continue
        kt = (k, str(s.get("t", "")))
        if kt not in seen:
            seen.add(kt)
            out.append(s)
    return out


def read_series(a, out_csv, name: str) -> list[dict]:
    """The time series ``name`` (a CSV file name) beside each results CSV of this run or report
    (the output folder's, then ``--merge``'s), each row tagged with its file (``_file``)."""
    rows = []
    for path in dict.fromkeys([Path(out_csv)] + _report_csvs(a, out_csv)):
        for r in read_rows(path.parent / name):
            rows.append({**r, "_file": str(path.parent / name)})
    return rows


def _report_csvs(a, out_csv) -> list[Path]:
    """The CSVs a ``--report-only`` report reads: the output folder's (when there is one) and ``--merge``'s."""
    return [p for p in [Path(out_csv)] if p.exists()] + [Path(p) for p in getattr(a, "merge", []) or []]


def sources(a, out_csv) -> str:
    """The results file(s) a run or a ``--report-only`` report read, for its printout."""
    if not getattr(a, "report_only", False):
        return str(out_csv)
    return ", ".join(map(str, _report_csvs(a, out_csv)))


def report_flagged(rows: list[dict], report, fields: list[str]) -> list[dict]:
    """After a report of every replica: name the flagged ones (``healthy`` 0: the health report
    found a problem; they stay in the CSV and in that report) with their problems, and call
    ``report(healthy_rows)`` again so that every table and fit is also printed without them.
    ``fields``: the task columns that name a replica.  Returns the flagged rows (none: prints nothing)."""
    bad = [r for r in rows if not int(r["healthy"])]
    if not bad:
        return bad
    print(f"\n{len(bad)} of {len(rows)} replicas are flagged by their health report (kept above, healthy=0):")
    for r in bad:
        print("  " + ", ".join(f"{k}={r[k]}" for k in fields) + f": {r.get('problems') or 'no problem recorded'}")
    good = [r for r in rows if int(r["healthy"])]
    if good:
        print(f"\nthe same over the {len(good)} healthy replicas only:")
        report(good)
    else:
        print("no healthy replica: nothing to report without them")
    return bad


def _key(task: dict) -> tuple:
    return tuple(sorted((k, str(v)) for k, v in task.items()))


def _row_key(row: dict, tasks: list[dict]) -> tuple:
    """The task key of a CSV row (its task columns, those of ``tasks``)."""
    return _key({k: row[k] for k in tasks[0]}) if tasks else ()


def _progress(done: int, total: int, label: str):
    if sys.stderr.isatty():
        print(f"\r{label}: {done}/{total} replicas", end="" if done < total else "\n", file=sys.stderr, flush=True)
    elif done == total or done % max(total // 10, 1) == 0:  # logs: a line every tenth
        print(f"{label}: {done}/{total} replicas", file=sys.stderr, flush=True)


def run_tasks(fn, tasks: list[dict], out_csv, fields: list[str], workers: int = 1, label: str = "run",
              backend: str = "local") -> list[dict]:
    """Run ``fn(**task) -> dict`` for every task not yet in ``out_csv``; return all rows of ``tasks``.

    ``fields`` are the CSV columns (task keys first, then the result keys).
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    out = Path(out_csv)
    out.parent.mkdir(parents=True, exist_ok=True)
    _check_header(out, fields)
    done = {}
    for r in read_rows(out):
        done[_row_key(r, tasks)] = r
    todo = [t for t in tasks if _key(t) not in done]
    new_file = not out.exists()
    with out.open("a", newline="") as f:
        w = csv.DictWriter(f, fields, extrasaction="ignore")
        if new_file:
            w.writeheader()

        def write(task, res):
            row = {**task, **res}
            w.writerow(row)
            f.flush()
            done[_key(task)] = {k: str(v) for k, v in row.items()}

        n0 = len(tasks) - len(todo)
        _progress(n0, len(tasks), label)
        if backend == "ray" and todo:
            _run_ray(fn, todo, workers, write, lambda i: _progress(n0 + i, len(tasks), label))
        elif workers <= 1:
            for i, t in enumerate(todo):
                write(t, fn(**t))
                _progress(n0 + i + 1, len(tasks), label)
        else:
            with ProcessPoolExecutor(max_workers=workers) as ex:
                futs = {ex.submit(fn, **t): t for t in todo}
                for i, fu in enumerate(as_completed(futs)):
                    write(futs[fu], fu.result())
                    _progress(n0 + i + 1, len(tasks), label)
    return [done[_key(t)] for t in tasks]


def _run_ray(fn, todo, workers, write, progress):
    try:
        import ray
    except ImportError as e:
        raise ImportError("the ray backend needs Ray: pip install 'tangle-gym[distributed]'") from e
    import os

    started = False
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                 log_to_driver=False)
        started = True
    try:
        def call(**task):  # ray.remote takes functions, not partials; cloudpickle carries fn along
            return fn(**task)

        remote = ray.remote(num_cpus=1)(call)
        pending = {remote.remote(**t): t for t in todo}
        k = 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                write(pending.pop(ref), ray.get(ref))
                k += 1
                progress(k)
    finally:
        if started:
            ray.shutdown()

"""Fits of the paper's functional forms, and the side-by-side table against its constants."""
from __future__ import annotations

import warnings

import numpy as np
from scipy import stats
from scipy.optimize import OptimizeWarning, curve_fit

__all__ = ["fit_exponential", "fit_power", "compare_table", "mean_ci", "welch_diff", "bca_interval", "pyplot"]


def _xy(x, y):
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape or x.size < 2:
        raise ValueError("x and y must have the same length, at least 2")
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2 or len(np.unique(x[ok])) < 2:
        raise ValueError("need at least two distinct finite x values")
    return x[ok], y[ok]


def fit_exponential(x, y) -> tuple[float, float]:
    """Least-squares fit of y = a exp(b x); returns (a, b).  Starts from the log-linear fit."""
    x, y = _xy(x, y)
    pos = y > 0
    b0, la0 = np.polyfit(x[pos], np.log(y[pos]), 1) if pos.sum() >= 2 else (0.0, np.log(max(y.mean(), 1e-12)))
    with warnings.catch_warnings():  # the covariance is not used; two points fit exactly
        warnings.simplefilter("ignore", OptimizeWarning)
        (a, b), _ = curve_fit(lambda t, a, b: a * np.exp(b * t), x, y, p0=(np.exp(la0), b0), maxfev=20000)
    return float(a), float(b)


def fit_power(x, y) -> tuple[float, float]:
    """Least-squares fit of y = a x^b (x > 0); returns (a, b)."""
    x, y = _xy(x, y)
    if np.any(x <= 0):
        raise ValueError("a power law needs x > 0")
    pos = y > 0
    b0, la0 = np.polyfit(np.log(x[pos]), np.log(y[pos]), 1) if pos.sum() >= 2 else (1.0, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        (a, b), _ = curve_fit(lambda t, a, b: a * t**b, x, y, p0=(np.exp(la0), b0), maxfev=20000)
    return float(a), float(b)


def mean_ci(x, level: float = 0.95) -> float:
    """Half-width of the t confidence interval of the mean of ``x`` (NaN for fewer than 2 values)."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return float("nan")
    return float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))


def welch_diff(x, ref, level: float = 0.95) -> tuple[float, float]:
    """(mean(x) - mean(ref), half-width of its Welch t interval); the half-width is 0 when both
    samples are constant."""
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    d = float(x.mean() - ref.mean())
    vx, vr = x.var(ddof=1) / len(x), ref.var(ddof=1) / len(ref)
    se = np.sqrt(vx + vr)
    if se == 0:
        return d, 0.0
    dof = se**4 / (vx**2 / (len(x) - 1) + vr**2 / (len(ref) - 1))
    return d, float(stats.t.ppf(0.5 + level / 2, dof) * se)


def bca_interval(draws, estimate: float, jackknife, level: float = 0.95) -> tuple[float, float]:
    """Bias-corrected and accelerated (BCa) bootstrap interval (Efron 1987).

    Args:
        draws: (B,) the statistic of each bootstrap resample; nan draws are left out.
        estimate: the statistic of the data as drawn.
        jackknife: (n,) the statistic with each of the n resampled units (e.g. piles) left out in
            turn; nan values are left out.
        level: coverage.

    The bias correction z0 is the normal quantile of the share of draws below ``estimate`` (ties
    count half), the acceleration a the jackknife's skewness term; the interval is the draws'
    quantiles at Phi(z0 + (z0 + z) / (1 - a (z0 + z))) for z = -+ z_{(1 + level) / 2}.  Where
    every draw lies on one side of ``estimate`` (z0 infinite) the bias correction is undefined and
    the percentile interval is returned, as it is where the acceleration is so large that
    1 - a (z0 + z) <= 0.  A resampled statistic biased towards 0, as a rank
    correlation of noisy means is, leaves the estimate near one end of a percentile interval;
    BCa moves the interval back about it.
    """
    d = np.asarray(draws, float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), float("nan")
    alpha = (1 - level) / 2
    below = (np.sum(d < estimate) + 0.5 * np.sum(d == estimate)) / d.size
    j = np.asarray(jackknife, float)
    j = j[np.isfinite(j)]
    if not 0 < below < 1 or not np.isfinite(estimate):
        return float(np.quantile(d, alpha)), float(np.quantile(d, 1 - alpha))
    z0 = stats.norm.ppf(below)
    u = j.mean() - j if j.size > 1 else np.zeros(1)
    den = 6 * np.sum(u ** 2) ** 1.5
    a = float(np.sum(u ** 3) / den) if den > 0 else 0.0
    z = stats.norm.ppf([alpha, 1 - alpha])
    if np.any(1 - a * (z0 + z) <= 0):  # an acceleration this large folds the map: no BCa interval
        return float(np.quantile(d, alpha)), float(np.quantile(d, 1 - alpha))
    q = stats.norm.cdf(z0 + (z0 + z) / (1 - a * (z0 + z)))
    return float(np.quantile(d, q[0])), float(np.quantile(d, q[1]))


def compare_table(law: str, ours: dict, paper: dict) -> str:
    """A printable table: constant, ours, paper, relative difference (ours - paper) / |paper|."""
    lines = [f"{law}", f"{'constant':>9} {'ours':>10} {'paper':>10} {'rel. diff':>10}"]
    for k, p in paper.items():
        o = ours[k]
        lines.append(f"{k:>9} {o:>10.4g} {p:>10.4g} {(o - p) / abs(p):>+10.1%}")
    return "\n".join(lines)


def pyplot():
    """matplotlib.pyplot on the headless Agg backend, or None (with a note) when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        import sys

        print("matplotlib missing (pip install 'tangle-gym[plot]'): no plot", file=sys.stderr)
        return None
    return plt


def save_figure(fig, path) -> None:
    """Write ``fig`` to ``path`` (PNG, 120 dpi; folders made), close it and say where: a
    long-running caller (the grid's resumes, a notebook) would otherwise keep every figure open."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"plot: {path}")

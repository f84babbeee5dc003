"""The statistics of the across-run reports: least-squares polynomial fits (one curve, or
every row of a matrix at once), bootstrap resampling of seeds or runs (rows resampled whole,
from an explicitly seeded generator), percentile intervals of the mean, the interval of a
quadratic coefficient widened by Student's t for few runs, and the call made from its sign;
the t interval of a mean over runs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
LEVEL = 0.95


@dataclass(frozen=True)
class Fit:
    coefficients: tuple[float, ...]  # highest power first
    r2: float


def fit(x: np.ndarray, y: np.ndarray, degree: int) -> Fit:
    coefficients = np.polyfit(x, y, degree)
    residual = float(np.sum((y - np.polyval(coefficients, x)) ** 2))
    total = float(np.sum((y - y.mean()) ** 2))
    return Fit(tuple(float(c) for c in coefficients), 1.0 - residual / total if total else 1.0)


def polyfits(x: np.ndarray, ys: np.ndarray, degree: int) -> np.ndarray:
    """Least-squares polynomials of ``degree`` through every row of ``ys`` against ``x``, NaN
    entries left out: rows x (degree + 1) coefficients, highest power first (np.polyfit's
    order), a row of NaN where fewer than degree + 1 points remain. Vectorised over the rows
    (the normal equations; x is a small range such as k = 1..12)."""
    x = np.asarray(x, dtype=float)
    ys = np.atleast_2d(np.asarray(ys, dtype=float))
    basis = np.vander(x, degree + 1)  # points x terms
    present = ~np.isnan(ys)
    weight = present.astype(float)
    normal = np.einsum("rp,pi,pj->rij", weight, basis, basis)
    rhs = np.einsum("rp,pi->ri", weight * np.where(present, ys, 0.0), basis)
    out = np.full((ys.shape[0], degree + 1), np.nan)
    ok = present.sum(axis=1) > degree
    if ok.any():
        out[ok] = np.linalg.solve(normal[ok], rhs[ok][..., None])[..., 0]
    return out


@dataclass(frozen=True)
class Interval:
    """An estimate over seeds (runs) and its bootstrap percentile interval (NaN bounds for
    one seed)."""

    mean: float
    lo: float
    hi: float
    n: int

    def excludes_zero(self) -> bool:
        return self.n > 1 and (self.lo > 0 or self.hi < 0)

    def sign(self) -> str:
        """'negative' or 'positive' when the interval excludes 0, else 'undecided'."""
        if not self.excludes_zero():
            return "undecided"
        return "negative" if self.hi < 0 else "positive"


def resampled_means(
    values: np.ndarray, rng: np.random.Generator, resamples: int = RESAMPLES
) -> np.ndarray:
    """The mean over axis 0 (the seeds, or runs) of each of ``resamples`` resamples of the
    rows, drawn with replacement from ``rng``: resamples x the rest of ``values``' shape. Rows
    are resampled whole, so a curve keeps its seeds together. A NaN (a run that did not get
    that far) is left out of its column's mean; NaN where a resample holds no value there."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    idx = rng.integers(0, n, size=(resamples, n))
    # how often each row was drawn, per resample: means as weighted sums, never a
    # resamples x rows x columns array
    draws = np.bincount((idx + n * np.arange(resamples)[:, None]).ravel(), minlength=resamples * n)
    weights = draws.reshape(resamples, n).astype(float)
    flat = values.reshape(n, -1)
    present = ~np.isnan(flat)
    counts = weights @ present
    sums = weights @ np.where(present, flat, 0.0)
    means = np.divide(sums, counts, out=np.full_like(sums, np.nan), where=counts > 0)
    return means.reshape((resamples, *values.shape[1:]))


def percentile_interval(samples: np.ndarray, level: float = LEVEL) -> tuple[Any, Any]:
    """The central ``level`` percentile interval over axis 0, NaN samples left out."""
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.nanpercentile(samples, [tail, 100.0 - tail], axis=0)
    return lo, hi


def column_means(values: np.ndarray) -> np.ndarray:
    """The mean over axis 0 of the entries that are not NaN (NaN where there are none)."""
    values = np.asarray(values, dtype=float)
    present = ~np.isnan(values)
    counts = present.sum(axis=0)
    sums = np.where(present, values, 0.0).sum(axis=0)
    return np.divide(sums, counts, out=np.full(values.shape[1:], np.nan), where=counts > 0)


def bootstrap_mean(
    values: np.ndarray, rng: np.random.Generator, resamples: int = RESAMPLES, level: float = LEVEL
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over axis 0 (the seeds) and the percentile interval of the mean of ``resamples``
    resamples of the seeds (:func:`resampled_means`); NaN entries are left out of a column's
    mean (the runs that conquered k, at k)."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    mean = column_means(values)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return mean, nan, nan.copy()
    lo, hi = percentile_interval(resampled_means(values, rng, resamples), level)
    return mean, lo, hi


def mean_interval(values: Any, seed: int = BOOTSTRAP_SEED) -> Interval:
    """The mean of per-seed values with its bootstrap interval (a fresh generator per call)."""
    values = np.asarray(values, dtype=float)
    mean, lo, hi = bootstrap_mean(values, np.random.default_rng(seed))
    return Interval(float(mean), float(lo), float(hi), len(values))


def student_t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom: exact for 1 and 2,
    else the Cornish-Fisher expansion in 1/df (within 0.2 % at df = 3, 1e-5 from df = 9)."""
    if df < 1:
        raise ValueError("df must be at least 1")
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) * math.sqrt(2 / (4 * p * (1 - p)))
    from statistics import NormalDist

    z = NormalDist().inv_cdf(p)
    terms = (
        (z**3 + z) / 4,
        (5 * z**5 + 16 * z**3 + 3 * z) / 96,
        (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384,
        (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160,
    )
    return z + sum(t / df ** (i + 1) for i, t in enumerate(terms))


def t_interval(values: Any, level: float = LEVEL) -> Interval:
    """The mean of per-run values with its Student-t interval, mean +- t(n - 1) s / sqrt(n)
    (s the sample standard deviation); NaN bounds for fewer than two values, and a NaN mean
    for none."""
    values = np.asarray(values, dtype=float)
    n = values.size
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = float(values.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, 1)
    half = student_t_quantile(0.5 + level / 2, n - 1) * float(values.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def a2_interval(
    k: np.ndarray, per_run: np.ndarray, seed: int = BOOTSTRAP_SEED, level: float = LEVEL
) -> Interval:
    """The quadratic coefficient a2 of the mean cost curve (mean at k over the runs that
    conquered k) with its ``level`` interval over runs: the runs resampled whole
    (``RESAMPLES`` times, a fresh ``default_rng(seed)``), the quadratic refitted to each
    resample's mean curve; the interval is a2 +- t(n - 1) * sqrt(n / (n - 1)) * the standard
    deviation of those refits. The percentile interval of so few runs is too narrow: with
    an a2 of 0 it excludes 0 for 2 runs in about 45 % of campaigns and for 12 runs in about
    11 %; this one in about 5 % (tests/test_analysis.py measures it)."""
    a2 = fit(k, column_means(per_run), 2).coefficients[0]
    n = per_run.shape[0]
    if n < 2:
        return Interval(a2, math.nan, math.nan, n)
    refits = polyfits(k, resampled_means(per_run, np.random.default_rng(seed)), 2)[:, 0]
    refits = refits[np.isfinite(refits)]
    if refits.size < 2:
        return Interval(a2, math.nan, math.nan, n)
    half = student_t_quantile(0.5 + level / 2, n - 1) * math.sqrt(n / (n - 1)) * float(refits.std())
    return Interval(a2, a2 - half, a2 + half, n)


def a2_call(iv: Interval | None) -> str:
    """Whether a2 is significantly positive, indistinguishable from 0 or significantly
    negative, by its 95 % interval over runs (never by one fit)."""
    if iv is None:
        return "not fitted (k < 3)"
    if iv.n < 2:
        return "undecided (one run)"
    return {
        "positive": "significantly positive",
        "negative": "significantly negative",
        "undecided": "indistinguishable from 0",
    }[iv.sign()]

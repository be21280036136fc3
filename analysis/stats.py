"""Critical values for the 95 % confidence intervals of the report, without scipy.

* Means (AR, ATS): Student t-interval, ``mean ± t(0.975, n-1) · s / sqrt(n)``.
* Standard deviations (SDR, SDTS): the chi-square interval for a normal sample,
  ``[s · sqrt((n-1) / χ²(0.975, n-1)), s · sqrt((n-1) / χ²(0.025, n-1))]``.
  Episode rewards and step counts are not normal (steps pile up at the step
  limit), so read it as approximate.
* Proportions (SR): the Wilson score interval, which stays inside [0, 1] and is
  sensible at 0 and n successes.

The t and chi-square distribution functions use the closed forms for integer
degrees of freedom (Abramowitz & Stegun 26.7.3-4 and 26.4.4-5); quantiles come
from bisection on them, to about 1e-12.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

CONFIDENCE = 0.95
Z975 = 1.959963984540054
"""The standard normal 0.975 quantile."""
_NORMAL_DF = 100_000
"""Above this many degrees of freedom the t quantile is the normal one."""


def t_two_sided_mass(t: float, df: int) -> float:
    """P(|T| < t) for Student's t with integer ``df`` >= 1 (A&S 26.7.3, 26.7.4)."""
    if t <= 0.0:
        return 0.0
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 1:
        total, term = 0.0, 1.0
        if df > 1:
            total = 1.0
            for k in range(1, (df - 3) // 2 + 1):
                term *= c2 * (2 * k) / (2 * k + 1)
                total += term
            total *= s * math.cos(theta)
        return 2.0 / math.pi * (theta + total)
    total, term = 1.0, 1.0
    for k in range(1, (df - 2) // 2 + 1):
        term *= c2 * (2 * k - 1) / (2 * k)
        total += term
    return s * total


@lru_cache(maxsize=4096)
def t_critical(df: int, confidence: float = CONFIDENCE) -> float:
    """The two-sided critical value t with P(|T| < t) = confidence; NaN for df < 1."""
    if df < 1:
        return math.nan
    if df > _NORMAL_DF:
        return Z975 if confidence == CONFIDENCE else _bisect(
            lambda x: math.erf(x / math.sqrt(2.0)), confidence, 0.0, 10.0
        )
    return _bisect(lambda x: t_two_sided_mass(x, df), confidence, 0.0, 1e4)


def chi2_sf(x: float, df: int) -> float:
    """Upper tail Q(x | df) of the chi-square distribution, integer ``df`` >= 1."""
    if x <= 0.0:
        return 1.0
    half = x / 2.0
    if df % 2 == 0:
        # Q = e^{-x/2} sum_{k < df/2} (x/2)^k / k!, summed in log space.
        logs = [k * math.log(half) - math.lgamma(k + 1) - half for k in range(df // 2)]
    else:
        root = math.sqrt(x)
        q0 = math.erfc(root / math.sqrt(2.0))
        # terms x^{k-1/2} / (1·3···(2k-1)) · sqrt(2/pi) e^{-x/2}, k = 1..(df-1)/2
        logs = []
        log_odd = 0.0
        for k in range(1, (df - 1) // 2 + 1):
            log_odd += math.log(2 * k - 1)
            logs.append(
                (k - 0.5) * math.log(x) - log_odd + 0.5 * math.log(2.0 / math.pi) - half
            )
        if not logs:
            return q0
        top = max(logs)
        return min(1.0, q0 + math.exp(top) * sum(math.exp(v - top) for v in logs))
    top = max(logs)
    return min(1.0, math.exp(top) * sum(math.exp(v - top) for v in logs))


@lru_cache(maxsize=8192)
def chi2_quantile(p: float, df: int) -> float:
    """x with P(X < x) = p for chi-square with integer ``df`` >= 1; NaN for df < 1."""
    if df < 1:
        return math.nan
    hi = float(df) + 20.0 * math.sqrt(2.0 * df) + 50.0
    return _bisect(lambda x: 1.0 - chi2_sf(x, df), p, 0.0, hi)


def _bisect(cdf, target: float, lo: float, hi: float) -> float:  # type: ignore[no-untyped-def]
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_interval(x: np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high): the mean of a sample with its 95 % t-interval; NaN bounds for
    fewer than 2 values."""
    n = len(x)
    mean = float(np.mean(x))
    if n < 2:
        return mean, math.nan, math.nan
    half = t_critical(n - 1) * float(np.std(x, ddof=1)) / math.sqrt(n)
    return mean, mean - half, mean + half


def wilson_interval(k: float, n: int, z: float = Z975) -> tuple[float, float]:
    """The Wilson score interval of ``k`` successes in ``n`` trials (95 % by default)."""
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return centre - half, centre + half


# ----------------------------------------------------------- vectorised forms
# These take a column of episode counts n and return one value per row; the
# metric functions call them through ``Expr.map_batches``.


def t_half_width_factor(n: np.ndarray) -> np.ndarray:
    """t(0.975, n-1) / sqrt(n) per count; NaN where n < 2."""
    out = np.full(len(n), np.nan)
    for i, k in enumerate(np.asarray(n, dtype=np.int64)):
        if k >= 2:
            out[i] = t_critical(int(k) - 1) / math.sqrt(k)
    return out


def sd_ci_factors(n: np.ndarray, upper: bool) -> np.ndarray:
    """sqrt((n-1) / χ²(q, n-1)) per count, q = 0.975 (lower) or 0.025 (upper); NaN n < 2."""
    q = (1.0 - CONFIDENCE) / 2.0 if upper else 1.0 - (1.0 - CONFIDENCE) / 2.0
    out = np.full(len(n), np.nan)
    for i, k in enumerate(np.asarray(n, dtype=np.int64)):
        if k >= 2:
            out[i] = math.sqrt((k - 1) / chi2_quantile(q, int(k) - 1))
    return out

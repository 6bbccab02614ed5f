"""One-dimensional distributions of noise factors, defined by their inverse CDF.

Every distribution maps unit-cube coordinates ``u`` in (0, 1) to values with
``ppf(u)`` (so Monte Carlo, Latin hypercube and Sobol' samples all go through
the same transform) and knows its ``support()`` (used to check, when a spec is
loaded, that every value a factor can take is physically allowed).

The parameters are those of the spec file, so a spec reads as it samples:

- ``normal``: ``mean``, ``sigma``.
- ``truncnormal``: ``mean``, ``sigma`` of the *parent* normal, cut to
  ``[lower, upper]`` (either may be omitted, i.e. infinite) and/or to
  ``mean +- clip_sigmas * sigma``. The mean of the truncated distribution
  differs from ``mean`` when the cut is asymmetric.
- ``uniform``: ``lower``, ``upper``.
- ``lognormal``: ``median`` (= exp(mu)) and ``sigma_log`` (sd of ln X),
  optionally cut to ``[lower, upper]``.
- ``discrete``: ``values`` with ``weights`` (summing to 1); ``ppf`` walks the
  cumulative weights over the values sorted ascending, so it is monotone.
- ``empirical``: the quantile function of a data column (``numpy.quantile``
  with ``method``, default ``"linear"``: piecewise-linear between order
  statistics, support = [min, max] of the data).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from scipy import special, stats


def _as_u(u) -> np.ndarray:
    return np.asarray(u, dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class Normal:
    mean: float
    sigma: float

    def ppf(self, u):
        return self.mean + self.sigma * special.ndtri(_as_u(u))

    def support(self) -> tuple[float, float]:
        return (-np.inf, np.inf) if self.sigma > 0 else (self.mean, self.mean)

    def moments(self) -> tuple[float, float]:
        return self.mean, self.sigma

    def to_dict(self) -> dict:
        return {"distribution": "normal", "mean": self.mean, "sigma": self.sigma}


@dataclasses.dataclass(frozen=True)
class TruncNormal:
    mean: float
    sigma: float
    lower: float  # final bounds (after clip_sigmas), may be -inf/inf
    upper: float
    clip_sigmas: float | None = None

    def _frozen(self):
        a = (self.lower - self.mean) / self.sigma
        b = (self.upper - self.mean) / self.sigma
        return stats.truncnorm(a, b, loc=self.mean, scale=self.sigma)

    def ppf(self, u):
        if self.sigma == 0:
            return np.full(np.shape(u), float(np.clip(self.mean, self.lower, self.upper)))
        return self._frozen().ppf(_as_u(u))

    def support(self) -> tuple[float, float]:
        return self.lower, self.upper

    def moments(self) -> tuple[float, float]:
        if self.sigma == 0:
            return float(np.clip(self.mean, self.lower, self.upper)), 0.0
        m, v = self._frozen().stats(moments="mv")
        return float(m), float(np.sqrt(v))

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"distribution": "truncnormal", "mean": self.mean, "sigma": self.sigma}
        if np.isfinite(self.lower):  # infinite bounds are left out: manifests are strict JSON
            d["lower"] = self.lower
        if np.isfinite(self.upper):
            d["upper"] = self.upper
        if self.clip_sigmas is not None:
            d["clip_sigmas"] = self.clip_sigmas
        return d


@dataclasses.dataclass(frozen=True)
class Uniform:
    lower: float
    upper: float

    def ppf(self, u):
        return self.lower + (self.upper - self.lower) * _as_u(u)

    def support(self) -> tuple[float, float]:
        return self.lower, self.upper

    def moments(self) -> tuple[float, float]:
        return 0.5 * (self.lower + self.upper), float((self.upper - self.lower) / np.sqrt(12.0))

    def to_dict(self) -> dict:
        return {"distribution": "uniform", "lower": self.lower, "upper": self.upper}


@dataclasses.dataclass(frozen=True)
class LogNormal:
    median: float
    sigma_log: float
    lower: float = 0.0
    upper: float = np.inf

    def _z_bounds(self) -> tuple[float, float]:
        mu = np.log(self.median)
        za = -np.inf if self.lower <= 0 else (np.log(self.lower) - mu) / self.sigma_log
        zb = np.inf if not np.isfinite(self.upper) else (np.log(self.upper) - mu) / self.sigma_log
        return za, zb

    def ppf(self, u):
        u = _as_u(u)
        if self.sigma_log == 0:
            return np.full(u.shape, float(np.clip(self.median, self.lower, self.upper)))
        za, zb = self._z_bounds()
        fa, fb = special.ndtr(za), special.ndtr(zb)
        z = special.ndtri(fa + u * (fb - fa))
        return self.median * np.exp(self.sigma_log * z)

    def support(self) -> tuple[float, float]:
        if self.sigma_log == 0:
            return self.median, self.median
        return self.lower, self.upper

    def moments(self) -> tuple[float, float]:
        s = self.sigma_log
        if s == 0:
            return self.median, 0.0
        za, zb = self._z_bounds()
        z = special.ndtr(zb) - special.ndtr(za)

        def raw(k):  # E[X^k] of the truncated lognormal
            return (self.median ** k * np.exp(0.5 * (k * s) ** 2)
                    * (special.ndtr(zb - k * s) - special.ndtr(za - k * s)) / z)

        m1, m2 = raw(1), raw(2)
        return float(m1), float(np.sqrt(max(m2 - m1 * m1, 0.0)))

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"distribution": "lognormal", "median": self.median, "sigma_log": self.sigma_log}
        if self.lower > 0:
            d["lower"] = self.lower
        if np.isfinite(self.upper):
            d["upper"] = self.upper
        return d


@dataclasses.dataclass(frozen=True)
class Discrete:
    values: tuple[float, ...]   # sorted ascending
    weights: tuple[float, ...]  # same order, sum 1

    def ppf(self, u):
        u = _as_u(u)
        cum = np.cumsum(self.weights)
        cum[-1] = 1.0  # weights sum to 1 within 1e-9; make the top exact
        idx = np.searchsorted(cum, u, side="right")
        idx = np.minimum(idx, len(self.values) - 1)
        return np.asarray(self.values, dtype=np.float64)[idx]

    def support(self) -> tuple[float, float]:
        return self.values[0], self.values[-1]

    def moments(self) -> tuple[float, float]:
        v, w = np.asarray(self.values), np.asarray(self.weights)
        m = float(np.sum(w * v))
        return m, float(np.sqrt(np.sum(w * (v - m) ** 2)))

    def to_dict(self) -> dict:
        return {"distribution": "discrete", "values": list(self.values), "weights": list(self.weights)}


@dataclasses.dataclass(frozen=True, eq=False)
class Empirical:
    file: str        # as written in the spec (relative to the spec file)
    column: str
    data: np.ndarray  # sorted, finite
    method: str = "linear"
    sha256: str = ""

    def ppf(self, u):
        return np.quantile(self.data, _as_u(u), method=self.method)

    def support(self) -> tuple[float, float]:
        return float(self.data[0]), float(self.data[-1])

    def moments(self) -> tuple[float, float]:
        # Of the quantile function itself (close to the data's own mean/std).
        u = (np.arange(1 << 16) + 0.5) / (1 << 16)
        x = self.ppf(u)
        return float(x.mean()), float(x.std())

    def to_dict(self) -> dict:
        return {"distribution": "empirical", "file": self.file, "column": self.column, "method": self.method,
                "n_data": int(self.data.size), "sha256": self.sha256}


Distribution = Normal | TruncNormal | Uniform | LogNormal | Discrete | Empirical

#: The fields each distribution accepts in a spec (besides the common ones).
DISTRIBUTION_FIELDS: dict[str, dict[str, bool]] = {
    # name -> {field: required}
    "normal": {"mean": True, "sigma": True},
    "truncnormal": {"mean": True, "sigma": True, "lower": False, "upper": False, "clip_sigmas": False},
    "uniform": {"lower": True, "upper": True},
    "lognormal": {"median": True, "sigma_log": True, "lower": False, "upper": False},
    "discrete": {"values": True, "weights": True},
    "empirical": {"file": True, "column": True, "method": False},
}

EMPIRICAL_METHODS = ("linear", "inverted_cdf", "interpolated_inverted_cdf", "hazen", "weibull",
                     "median_unbiased", "normal_unbiased", "nearest", "lower", "higher", "midpoint")

__all__ = ["Normal", "TruncNormal", "Uniform", "LogNormal", "Discrete", "Empirical", "Distribution",
           "DISTRIBUTION_FIELDS", "EMPIRICAL_METHODS"]

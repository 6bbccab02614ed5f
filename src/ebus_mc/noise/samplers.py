"""Seeded samples of the unit hypercube (0, 1)^d: plain Monte Carlo, Latin hypercube, Sobol'.

``Spec.ppf`` maps them to factor values. All three are deterministic for a
seed, and every value lies strictly inside (0, 1), so inverse CDFs of
unbounded distributions never return +-inf.

- ``"mc"``: ``numpy.random.default_rng(seed).random((n, d))``.
- ``"lhs"``: ``scipy.stats.qmc.LatinHypercube`` (random position inside each
  of the n strata per dimension).
- ``"sobol"``: ``scipy.stats.qmc.Sobol`` scrambled (Owen LMS + digital shift),
  seeded. Its balance properties need n a power of 2; for other n the first n
  points of the 2^m sequence are returned (exactly what scipy would give) and
  a ``SamplerWarning`` names the nearest powers of 2. Points are moved to the
  centre of their 2^-30 grid cell so none is exactly 0.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

SAMPLERS = ("mc", "lhs", "sobol")
SOBOL_BITS = 30
_EPS = 2.0 ** -53


class SamplerWarning(UserWarning):
    """A sample is valid but weaker than it could be (e.g. Sobol' with n not a power of 2)."""


def _check(d: int, n: int, sampler: str) -> None:
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; expected one of {', '.join(SAMPLERS)}")
    for label, v in (("d", d), ("n", n)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{label} = {v!r} must be a positive integer")


def _open_interval(u: np.ndarray) -> np.ndarray:
    return np.clip(u, _EPS, 1.0 - _EPS)


def sample_unit(d: int, n: int, sampler: str = "mc", seed: int = 0) -> np.ndarray:
    """``n`` points in (0, 1)^d, shape (n, d), reproducible for ``seed``."""
    _check(d, n, sampler)
    if sampler == "mc":
        return _open_interval(np.random.default_rng(seed).random((n, d)))
    if sampler == "lhs":
        from scipy.stats import qmc  # lazy: the CLI checks --sampler against SAMPLERS without scipy (a second)

        return _open_interval(qmc.LatinHypercube(d, scramble=True, rng=seed).random(n))
    # sobol
    if n > 2 ** SOBOL_BITS:
        raise ValueError(f"n = {n} exceeds the 2^{SOBOL_BITS} points of a {SOBOL_BITS}-bit Sobol' sequence")
    m = math.ceil(math.log2(n))
    if n != 2 ** m:
        lower = 2 ** (m - 1) if m > 0 else 1
        warnings.warn(f"Sobol' sample of n = {n} is not a power of 2, so it loses the balance properties; "
                      f"n = {lower} or n = {2 ** m} would keep them", SamplerWarning, stacklevel=2)
    from scipy.stats import qmc  # lazy: see above

    eng = qmc.Sobol(d, scramble=True, bits=SOBOL_BITS, rng=seed)
    u = eng.random_base2(m)[:n]
    return u + 2.0 ** -(SOBOL_BITS + 1)


__all__ = ["sample_unit", "SAMPLERS", "SamplerWarning"]

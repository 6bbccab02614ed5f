"""Statistics of least-squares residuals shared by the fits against measurements (``calibrate``: the power of a
mission; ``roadload``: its traction force).

Gauss-Newton: cov = s^2 (J^T J)^-1, s^2 = RSS / (n - k) (``white_covariance``). The residuals of a model
against a logged signal are autocorrelated (a missed hill lasts many seconds), which that formula ignores; an
AR(1) effective sample size n_eff = n (1 - rho) / (1 + rho), rho the lag-1 autocorrelation of the residuals,
inflates it by n / n_eff (``ar1_inflation``).
"""

from __future__ import annotations

import numpy as np


def ar1_inflation(residuals: np.ndarray) -> tuple[float, float]:
    """(rho, n / n_eff): the lag-1 autocorrelation of least-squares residuals (clipped to [0, 0.999]) and the
    factor an AR(1) effective sample size n_eff = n (1 - rho) / (1 + rho) inflates the covariance by."""
    r = np.asarray(residuals, dtype=float)
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if r.size > 3 and np.std(r) > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    return rho, (1.0 + rho) / (1.0 - rho)


def white_covariance(jacobian: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """s^2 (J^T J)^-1 (pseudo-inverse) with s^2 = RSS / (n - k): the covariance of the fitted coefficients for
    independent residuals (n residuals, k coefficients: the Jacobian's shape)."""
    r = np.asarray(residuals, dtype=float)
    return float(r @ r) / max(r.size - jacobian.shape[1], 1) * np.linalg.pinv(jacobian.T @ jacobian)

"""Noise levels of a least-squares fit estimated from its own residuals (variance components).

A fit weights each group of observations (points, pixels, orientations, robot-pose priors) by
an assumed sigma. When an assumed sigma is wrong the Gauss-Newton covariance is wrong in size
and in shape (the groups trade off against each other with the wrong weights). Variance
component estimation (Foerstner's iteration) rescales each group's sigma by
``sum(r_g^2) / redundancy_g``, the group's share of the degrees of freedom: the diagonal of
``I - J (J^T J)^-1 J^T`` summed over the group's rows. Iterated with the fit, every group's
whitened residuals end up with unit variance and the covariance with ``s^2 = 1`` is the right size.
"""
from __future__ import annotations

from typing import Any

import numpy as np

#: Smallest redundancy (degrees of freedom) a group needs for its sigma to be estimated.
MIN_REDUNDANCY = 2.0

#: Range of one rescaling step (a factor on the variance).
FACTOR_RANGE = (1e-4, 1e4)


def dense(J: Any) -> np.ndarray:
    """A (sparse or dense) Jacobian as a dense array."""
    return J.toarray() if hasattr(J, "toarray") else np.asarray(J, float)


def parameter_covariance(J: Any) -> np.ndarray:
    """(J^T J)^-1 of a whitened Jacobian (pseudo-inverse when singular)."""
    J = dense(J)
    try:
        return np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(J.T @ J)


def leverage(J: Any) -> np.ndarray:
    """(m,) diagonal of the hat matrix J (J^T J)^-1 J^T: the share of each residual the fit absorbs."""
    J = dense(J)
    return np.clip(np.einsum("ij,ij->i", J @ parameter_covariance(J), J), 0.0, 1.0)


def cluster_corrected(J: Any, r: np.ndarray, clusters: list, floor: float = 0.05) -> np.ndarray:
    """Residuals ``r`` (m,) with every cluster's (``clusters``: row indices of one view each)
    multiplied by ``(I - H_gg)^-1/2``, H_gg its block of the hat matrix: the residuals' covariance
    is ``I - H``, so the corrected clusters have unit covariance again (what a wild bootstrap by
    cluster needs). Per-row leverage misses that a view's rows share the directions they determine:
    each row's leverage is small, the view's block is not. Eigenvalues of ``I - H_gg`` below ``floor``
    are raised to it."""
    J = dense(J)
    M = parameter_covariance(J)
    out = np.asarray(r, float).copy()
    for rows in clusters:
        A = J[rows]
        mu, W = np.linalg.eigh(np.eye(len(rows)) - A @ M @ A.T)
        out[rows] = (W / np.sqrt(np.clip(mu, floor, None))) @ (W.T @ out[rows])
    return out


def variance_factors(J: Any, r: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Per group: the factor its variance should be multiplied by, from whitened residuals ``r``
    (m,) and Jacobian ``J`` (m, n) at the solution; ``groups`` (m,) holds each row's group index
    (0 .. G-1). A group with too little redundancy keeps factor 1."""
    h = leverage(J)
    n_groups = int(groups.max()) + 1
    red = np.bincount(groups, weights=1.0 - h, minlength=n_groups)
    ss = np.bincount(groups, weights=r ** 2, minlength=n_groups)
    f = np.ones(n_groups)
    ok = red >= MIN_REDUNDANCY
    f[ok] = np.clip(ss[ok] / red[ok], *FACTOR_RANGE)
    return f


#: Largest ratio between the covariance's and the bootstrap's sigma of one quantity for the two
#: to count as agreeing (the bootstrap's own sampling error at 30 re-solves is ~13 %).
AGREEMENT = 1.5


def choose_sigma(cov: np.ndarray, boot: np.ndarray) -> tuple[str, np.ndarray, str]:
    """Which 1-sigma to use, the sigma and why: ``(use, sigma, why)`` from the covariance's and the
    bootstrap's sigmas of the same quantities (bootstrap NaN or empty: none ran).

    The covariance (noise estimated from the residuals) when the bootstrap did not run or agrees
    within :data:`AGREEMENT` on every quantity: it needs no resampling and has no sampling error.
    Otherwise the larger of the two, quantity by quantity: a bootstrap much larger than the
    covariance sees an error the model does not have (e.g. pose-dependent robot error), one much
    smaller a direction the resamples cannot vary (too few views)."""
    cov = np.asarray(cov, float)
    boot = np.asarray(boot, float)
    if boot.size == 0 or not np.all(np.isfinite(boot)):
        return ("covariance", cov, "no bootstrap ran: the Gauss-Newton covariance, with every noise level "
                "estimated from the residuals")
    ratio = np.maximum(cov, boot) / np.maximum(np.minimum(cov, boot), 1e-300)
    if np.all(ratio <= AGREEMENT):
        return ("covariance", cov, f"the covariance (noise estimated from the residuals) and the bootstrap agree "
                f"within {float(ratio.max()):.2f}x on every quantity (limit {AGREEMENT}x); the covariance has no "
                "resampling error")
    k = int(np.argmax(ratio))
    return ("larger", np.maximum(cov, boot), f"the covariance and the bootstrap disagree by {float(ratio[k]):.2f}x "
            f"(quantity {k}, limit {AGREEMENT}x): the larger of the two, quantity by quantity")

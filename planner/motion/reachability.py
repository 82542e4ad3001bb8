"""Time-optimal path parametrisation by reachability analysis (TOPP-RA), compiled for the planner's case.

The planner times every segment with joint acceleration limits (constant, symmetric) and joint velocity
limits given per grid point (the probe speed limit near the tissue folds into them). For these constraints
the stage problems of TOPP-RA (Pham and Pham, 2018: backward pass of controllable sets, then the greedy
forward pass) are small linear programs in the path acceleration u and the squared path speed x, solved here
exactly one stage at a time:

* the constraints of stage i: the joint accelerations at s_i and, by the interpolation discretisation, at
  s_(i+1) (with x_(i+1) = x_i + 2 delta_i u), |q' u + q'' x| <= a_max; x within the velocity bound of s_i;
  x + 2 delta_i u within the controllable set of stage i + 1; |u|, |x| <= 1e8;
* the controllable set is the projection of that polygon on x, computed by eliminating u (Fourier-Motzkin
  over every pair of an upper and a lower bound on u, in exact pairwise form, no division by small
  coefficients);
* the forward pass takes at x_i the largest feasible u (a one-variable problem) and applies toppra's own
  safeguards (x_(i+1) lowered by max(1e-8, 0.01 %) then clamped into the controllable set).

These are toppra's problem and rules (same discretisation, bounds and safeguards), so the parametrisation is
toppra's with its seidel solver up to rounding (toppra's stage objectives also carry a 1e-9 u term, which can
move its bounds on x by about 1e-9 |u| at most; the projection here gives the exact range). Whenever a stage problem is infeasible, where toppra would
retry or fail with its own messages, :func:`parametrize` reports failure and the caller runs toppra itself.
"""
from __future__ import annotations

import numpy as np
from numba import njit

#: bounds on u and x in every stage problem (toppra's seidel solver: VAR_MIN / VAR_MAX)
VAR_BOUND = 1e8
#: toppra's tolerances: a u-coefficient of the one-variable forward problem below this is ignored; the
#: forward pass lowers each next squared speed by max(X_TINY, 0.01 %); the start must lie in K_0 within SMALL
U_TINY = 1e-10
X_TINY = 1e-8
SMALL = 1e-5


@njit(cache=True)
def _rows(ps, pss, alim, deltas, i, A, B, C):  # pragma: no cover - compiled
    """Rows A u + B x + C <= 0 of stage i's acceleration constraints (at s_i, then at s_(i+1))."""
    d = ps.shape[1]
    n = ps.shape[0] - 1
    for j in range(d):
        a0, b0 = ps[i, j], pss[i, j]
        if i < n:
            a1 = ps[i + 1, j] + 2.0 * deltas[i] * pss[i + 1, j]
            b1 = pss[i + 1, j]
        else:
            a1, b1 = a0, b0
        A[j], B[j], C[j] = a0, b0, -alim[j]
        A[d + j], B[d + j], C[d + j] = -a0, -b0, -alim[j]
        A[2 * d + j], B[2 * d + j], C[2 * d + j] = a1, b1, -alim[j]
        A[3 * d + j], B[3 * d + j], C[3 * d + j] = -a1, -b1, -alim[j]


@njit(cache=True)
def _x_range(A, B, C, n, x_lo, x_hi):  # pragma: no cover - compiled
    """The range of x over {(u, x): A u + B x + C <= 0 (first n rows), |u| <= VAR_BOUND, x_lo <= x <= x_hi},
    by eliminating u; (lo, hi) with lo > hi when empty."""
    lo, hi = x_lo, x_hi
    for k in range(n):  # rows without u bound x directly
        if A[k] == 0.0:
            if B[k] > 0.0:
                hi = min(hi, -C[k] / B[k])
            elif B[k] < 0.0:
                lo = max(lo, -C[k] / B[k])
            elif C[k] > 0.0:
                return 1.0, 0.0
    for k in range(n + 1):  # upper bounds on u: a_k > 0 (row n: u <= VAR_BOUND)
        if k < n:
            ak, bk, ck = A[k], B[k], C[k]
            if not ak > 0.0:
                continue
        else:
            ak, bk, ck = 1.0, 0.0, -VAR_BOUND
        for m in range(n + 1):  # lower bounds on u: a_m < 0 (row n: -u <= VAR_BOUND)
            if m < n:
                am, bm, cm = A[m], B[m], C[m]
                if not am < 0.0:
                    continue
            else:
                am, bm, cm = -1.0, 0.0, -VAR_BOUND
            beta = ak * bm - am * bk  # (-a_m) row_k + a_k row_m: beta x + gamma <= 0
            gamma = ak * cm - am * ck
            if beta > 0.0:
                hi = min(hi, -gamma / beta)
            elif beta < 0.0:
                lo = max(lo, -gamma / beta)
            elif gamma > 0.0:
                return 1.0, 0.0
    return lo, hi


@njit(cache=True)
def _topp(ps, pss, alim, xbound, grid):  # pragma: no cover - compiled
    """(ok, squared path speeds (N+1,)) of the rest-to-rest time-optimal parametrisation; ok False where a
    stage problem is infeasible (the caller then runs toppra)."""
    n = grid.shape[0] - 1
    d = ps.shape[1]
    deltas = grid[1:] - grid[:-1]
    A = np.empty(4 * d + 2)
    B = np.empty(4 * d + 2)
    C = np.empty(4 * d + 2)
    K = np.zeros((n + 1, 2))
    xs = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):  # controllable sets, from rest at the end
        _rows(ps, pss, alim, deltas, i, A, B, C)
        r = 4 * d
        A[r], B[r], C[r] = -2.0 * deltas[i], -1.0, K[i + 1, 0]
        A[r + 1], B[r + 1], C[r + 1] = 2.0 * deltas[i], 1.0, -K[i + 1, 1]
        lo, hi = _x_range(A, B, C, r + 2, max(-VAR_BOUND, xbound[i, 0]), min(VAR_BOUND, xbound[i, 1]))
        if not lo <= hi:
            return False, xs
        K[i, 0], K[i, 1] = max(lo, 0.0), hi
    if SMALL < K[0, 0] or K[0, 1] + SMALL < 0.0:  # the start at rest is not controllable
        return False, xs
    for i in range(n):  # forward pass: the largest controllable path acceleration at each stage
        _rows(ps, pss, alim, deltas, i, A, B, C)
        r = 4 * d
        A[r], B[r], C[r] = -2.0 * deltas[i], -1.0, K[i + 1, 0]
        A[r + 1], B[r + 1], C[r + 1] = 2.0 * deltas[i], 1.0, -K[i + 1, 1]
        x = xs[i]
        u_lo, u_hi = -VAR_BOUND, VAR_BOUND
        for k in range(r + 2):
            if A[k] > U_TINY:
                u = -(B[k] * x + C[k]) / A[k]
                if u < u_hi:
                    u_hi = u
            elif A[k] < -U_TINY:
                u = -(B[k] * x + C[k]) / A[k]
                if u > u_lo:
                    u_lo = u
        if u_lo > u_hi:
            return False, xs
        x_next = x + 2.0 * deltas[i] * u_hi
        x_next = max(x_next - X_TINY, 0.9999 * x_next)
        xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
    return True, xs


def parametrize(ps: np.ndarray, pss: np.ndarray, a_max: np.ndarray, xbound: np.ndarray, grid: np.ndarray
                ) -> np.ndarray | None:
    """Path speeds sd (N+1,) at ``grid`` (N+1,) of the rest-to-rest time-optimal parametrisation of a path with
    derivatives ``ps`` = q'(s), ``pss`` = q''(s) (N+1, dof) there, symmetric joint acceleration limits
    ``a_max`` (dof,) and bounds ``xbound`` (N+1, 2) on the squared path speed (from the velocity limits, as
    toppra computes them); None where a stage problem is infeasible."""
    ok, xs = _topp(np.ascontiguousarray(ps, float), np.ascontiguousarray(pss, float), np.ascontiguousarray(a_max, float),
                   np.ascontiguousarray(xbound, float), np.ascontiguousarray(grid, float))
    return np.sqrt(xs) if ok else None

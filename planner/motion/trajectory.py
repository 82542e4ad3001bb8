"""The timed joint trajectory: a piecewise cubic polynomial q(t) in radians over seconds.

:class:`JointTrajectory` is used like toppra's output: ``traj(t)`` positions (rad),
``traj(t, 1)`` velocities (rad/s), ``traj(t, 2)`` accelerations (rad/s^2) for a
scalar or an array of times, and ``traj.duration`` (s). It stores the
breakpoints and the polynomial coefficients exactly (scipy PPoly layout), so a
trajectory written to JSON and read back evaluates bit-for-bit the same. Evaluation is a compiled kernel that
gives scipy PPoly's values bit for bit; splines (:func:`cubic_spline`) solve scipy CubicSpline's system,
equal to it to rounding.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline
from scipy.special import poch

from ..errors import PlanInputError, bad_input

if TYPE_CHECKING:
    from robots.typing import ArrayLike


@dataclass(frozen=True)
class JointTrajectory:
    """Piecewise cubic joint trajectory.

    breakpoints : (n+1,) increasing times in seconds, starting at 0.
    coefficients : (4, n, dof) scipy PPoly coefficients, highest power first, per interval
        in local time ``t - breakpoints[i]``; positions in radians.
    """

    breakpoints: np.ndarray
    coefficients: np.ndarray
    _derivs: dict[int, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        x, c = _checked(self.breakpoints, self.coefficients, "JointTrajectory")
        object.__setattr__(self, "breakpoints", x)
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_derivs", {0: c})

    @property
    def duration(self) -> float:
        """Total time in seconds."""
        return float(self.breakpoints[-1] - self.breakpoints[0])

    @property
    def dof(self) -> int:
        return int(self.coefficients.shape[2])

    def __call__(self, t, order: int = 0) -> np.ndarray:
        """Joint positions (order 0), velocities (1) or accelerations (2) at times ``t`` (s).

        Times are clipped to [0, duration] (the robot rests at both ends).
        """
        if order not in (0, 1, 2, 3):
            raise bad_input(PlanInputError, "order", order, "use 0 (position), 1 (velocity), 2 (acceleration) or 3")
        t = np.asarray(t, dtype=np.float64)
        c = self.order_coefficients(order)
        out = np.empty((t.size, c.shape[2]))
        _evaluate(self.breakpoints, c, np.ascontiguousarray(t.reshape(-1)), out)
        return out.reshape(t.shape + (c.shape[2],))

    def order_coefficients(self, order: int) -> np.ndarray:
        """PPoly coefficients (scipy layout) of the ``order``-th derivative (0: the positions'), cached."""
        c = self._derivs.get(order)
        if c is None:
            c = self._derivs[order] = derivative_coefficients(self.coefficients, order)
        return c

    def to_dict(self) -> dict:
        return {"kind": "ppoly", "breakpoints": self.breakpoints.tolist(),
                "coefficients": self.coefficients.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> JointTrajectory:
        if not isinstance(d, dict) or d.get("kind") != "ppoly":
            raise bad_input(PlanInputError, "trajectory.kind", d.get("kind") if isinstance(d, dict) else d,
                            "expected a trajectory written by JointTrajectory.to_dict (kind 'ppoly')")
        return cls(*_checked(d["breakpoints"], d["coefficients"], "trajectory"))


def _checked(breakpoints: ArrayLike, coefficients: ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(breakpoints, coefficients) as contiguous float arrays, or a PlanInputError naming ``name``.breakpoints or
    ``name``.coefficients (``name``: "trajectory" in a plan file)."""
    try:
        x = np.ascontiguousarray(breakpoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise bad_input(PlanInputError, f"{name}.breakpoints", repr(breakpoints)[:60], "give a list of times (s)") from None
    try:
        c = np.ascontiguousarray(coefficients, dtype=np.float64)
    except (TypeError, ValueError):
        raise bad_input(PlanInputError, f"{name}.coefficients", repr(coefficients)[:60],
                        "give (order+1, pieces, dof) nested lists of numbers") from None
    if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0):
        raise bad_input(PlanInputError, f"{name}.breakpoints", x.shape if x.ndim != 1 else x[:5],
                        "need at least two strictly increasing finite times (s)")
    if c.ndim != 3 or c.shape[1] != x.size - 1 or not np.all(np.isfinite(c)):
        raise bad_input(PlanInputError, f"{name}.coefficients.shape", c.shape,
                        f"expected (order+1, {x.size - 1}, dof) finite PPoly coefficients")
    return x, c


def derivative_coefficients(c: np.ndarray, nu: int) -> np.ndarray:
    """PPoly coefficients of the ``nu``-th derivative (scipy PPoly.derivative's, bit for bit)."""
    c2 = c[:-nu].copy() if nu else c.copy()
    if c2.shape[0] == 0:
        c2 = np.zeros((1,) + c2.shape[1:])
    c2 *= poch(np.arange(c2.shape[0], 0, -1), nu)[:, None, None]
    return c2


@njit(cache=True)
def interval_of(x: np.ndarray, tv: float, i: int) -> int:  # pragma: no cover - compiled
    """The piece of breakpoints x holding tv in [x[0], x[-1]] (x[i] <= tv < x[i+1], the last one closed),
    searched from the previous piece ``i`` (scipy PPoly's interval rule)."""
    n = x.shape[0] - 1
    if tv == x[n]:
        return n - 1
    if x[i] <= tv < x[i + 1]:
        return i
    lo, hi = 0, n - 1
    if tv >= x[i]:
        lo = i
    else:
        hi = i
    while lo < hi:
        mid = (lo + hi) // 2
        if tv < x[mid]:
            hi = mid
        elif tv >= x[mid + 1]:
            lo = mid + 1
        else:
            return mid
    return lo


@njit(cache=True)
def _evaluate(x, c, t, out):  # pragma: no cover - compiled
    """out[m] = the piecewise polynomial (breakpoints x, scipy PPoly coefficients c) at t[m] clipped to
    [x[0], x[-1]] (NaN at NaN): scipy's interval rule (x[i] <= t < x[i+1], the last interval closed) and its
    power sums, term by term in the same order, so the values are scipy PPoly's bit for bit."""
    n = x.shape[0] - 1
    k = c.shape[0]
    dof = c.shape[2]
    i = 0
    for m in range(t.shape[0]):
        tv = t[m]
        if tv != tv:
            out[m, :] = np.nan
            continue
        tv = min(max(tv, x[0]), x[n])
        i = interval_of(x, tv, i)
        s = tv - x[i]
        for j in range(dof):
            out[m, j] = 0.0
        z = 1.0
        for kp in range(k):
            for j in range(dof):
                out[m, j] = out[m, j] + c[k - kp - 1, i, j] * z
            if kp < k - 1:
                z *= s


@njit(cache=True)
def _spline(x, y, natural):  # pragma: no cover - compiled
    """PPoly coefficients (4, n-1, dof) of the cubic spline through y (n, dof) at x (n,), n >= 3: zero second
    derivative at both ends (natural) or zero first derivative (clamped). scipy CubicSpline's tridiagonal
    system for the knot slopes and its coefficient formulas, solved by elimination without pivoting (the
    system is diagonally dominant)."""
    n, dof = y.shape
    dx = x[1:] - x[:-1]
    slope = np.empty((n - 1, dof))
    for i in range(n - 1):
        for j in range(dof):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / dx[i]
    lower = np.zeros(n)  # row i: lower[i] s[i-1] + diag[i] s[i] + upper[i] s[i+1] = b[i]
    diag = np.empty(n)
    upper = np.zeros(n)
    b = np.empty((n, dof))
    for i in range(1, n - 1):
        lower[i], diag[i], upper[i] = dx[i], 2 * (dx[i - 1] + dx[i]), dx[i - 1]
        for j in range(dof):
            b[i, j] = 3 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
    if natural:
        diag[0], upper[0] = 2 * dx[0], dx[0]
        diag[n - 1], lower[n - 1] = 2 * dx[n - 2], dx[n - 2]
        for j in range(dof):
            b[0, j] = 3 * (y[1, j] - y[0, j])
            b[n - 1, j] = 3 * (y[n - 1, j] - y[n - 2, j])
    else:
        diag[0], diag[n - 1] = 1.0, 1.0
        for j in range(dof):
            b[0, j] = 0.0
            b[n - 1, j] = 0.0
    for i in range(1, n):  # forward elimination
        w = lower[i] / diag[i - 1]
        diag[i] = diag[i] - w * upper[i - 1]
        for j in range(dof):
            b[i, j] = b[i, j] - w * b[i - 1, j]
    sl = np.empty((n, dof))
    for j in range(dof):
        sl[n - 1, j] = b[n - 1, j] / diag[n - 1]
    for i in range(n - 2, -1, -1):
        for j in range(dof):
            sl[i, j] = (b[i, j] - upper[i] * sl[i + 1, j]) / diag[i]
    c = np.empty((4, n - 1, dof))
    for i in range(n - 1):
        for j in range(dof):
            t = (sl[i, j] + sl[i + 1, j] - 2 * slope[i, j]) / dx[i]
            c[0, i, j] = t / dx[i]
            c[1, i, j] = (slope[i, j] - sl[i, j]) / dx[i] - t
            c[2, i, j] = sl[i, j]
            c[3, i, j] = y[i, j]
    return c


def cubic_spline(x: ArrayLike, y: ArrayLike, natural: bool = False) -> JointTrajectory:
    """Cubic spline through ``y`` (k, dof) at increasing ``x`` (k,), from x = 0: natural (zero second derivative
    at both ends) or clamped (at rest at both ends), as scipy's CubicSpline computes it (to rounding)."""
    x = np.ascontiguousarray(x, float)
    y = np.ascontiguousarray(y, float)
    if y.ndim != 2 or y.shape[0] != x.size or y.shape[0] < 2:
        raise bad_input(PlanInputError, "q.shape", y.shape, f"expected ({x.size}, dof) with at least 2 rows")
    if x.size < 3:  # a single piece: scipy's two-point spline
        cs = CubicSpline(x, y, axis=0, bc_type="natural" if natural else "clamped")
        return JointTrajectory(cs.x, cs.c)
    return JointTrajectory(x, _spline(x, y, natural))


def rest_to_rest_spline(times: ArrayLike, q: ArrayLike) -> JointTrajectory:
    """Cubic spline through ``q`` (k, dof) at ``times`` (k,) s with zero velocity at both ends."""
    times = np.asarray(times, float)
    return cubic_spline(times - times[0], q)


def dwell(q: ArrayLike, duration: float) -> JointTrajectory:
    """Stand still at ``q`` (rad) for ``duration`` seconds."""
    q = np.asarray(q, float).reshape(-1)
    if not (np.isfinite(duration) and duration > 0):
        raise bad_input(PlanInputError, "dwell duration", duration, "a dwell must last a positive number of seconds")
    c = np.zeros((4, 1, q.size))
    c[3, 0] = q
    return JointTrajectory(np.array([0.0, duration]), c)


def concatenate(parts: Sequence[JointTrajectory]) -> JointTrajectory:
    """Join trajectories end to start in time (each part's start must equal the previous end)."""
    parts = list(parts)
    if not parts:
        raise bad_input(PlanInputError, "parts", parts, "need at least one trajectory to concatenate")
    xs, cs = [np.array([0.0])], []
    t0 = 0.0
    for p in parts:
        k = p.coefficients.shape[0]
        c = p.coefficients
        if k < 4:  # lift to cubic
            c = np.concatenate([np.zeros((4 - k,) + c.shape[1:]), c], axis=0)
        elif k > 4:
            raise bad_input(PlanInputError, "trajectory order", k - 1, "only cubic (or lower) pieces can be joined")
        xs.append(t0 + p.breakpoints[1:] - p.breakpoints[0])
        cs.append(c)
        t0 = xs[-1][-1]
    return JointTrajectory(np.concatenate(xs), np.concatenate(cs, axis=1))


@njit(cache=True)
def _peaks(x: np.ndarray, c: np.ndarray, order: int) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`peak_abs` of the cubic pieces c (4, m, dof) on breakpoints x (m + 1,), the same arithmetic."""
    m, dof = c.shape[1], c.shape[2]
    out = np.zeros(dof)
    for i in range(m):
        h = x[i + 1] - x[i]
        for j in range(dof):
            c0, c1, c2 = c[0, i, j], c[1, i, j], c[2, i, j]
            if order == 2:
                v = max(abs(2 * c1), abs(6 * c0 * h + 2 * c1))
            else:
                v = max(abs(c2), abs(3 * c0 * h * h + 2 * c1 * h + c2))
                if c0 != 0:
                    tau = -c1 / (3 * c0)
                    if tau > 0 and tau < h:
                        vert = abs(c2 - c1 * c1 / (3 * c0))
                        if vert > v:
                            v = vert
            if v > out[j]:
                out[j] = v
    return out


def peak_abs(traj: JointTrajectory, order: int) -> np.ndarray:
    """Exact max over time of |d^order q / dt^order| per joint (order 1 or 2) of a cubic trajectory.

    Acceleration is linear on each piece (extrema at piece ends); velocity is quadratic (extrema at
    piece ends or at the vertex). Exact, so no overshoot between samples can hide.
    """
    c = traj.coefficients
    if c.shape[0] != 4:
        raise bad_input(PlanInputError, "trajectory order", c.shape[0] - 1, "peak_abs handles cubic pieces")
    if order not in (1, 2):
        raise bad_input(PlanInputError, "order", order, "use 1 (velocity) or 2 (acceleration)")
    return _peaks(traj.breakpoints, c, order)


def reverse(traj: JointTrajectory) -> JointTrajectory:
    """The same motion run backwards in time: r(t) = traj(duration - t), exactly (cubic pieces)."""
    c = traj.coefficients
    if c.shape[0] != 4:
        raise bad_input(PlanInputError, "trajectory order", c.shape[0] - 1, "reverse handles cubic pieces")
    h = np.diff(traj.breakpoints)[:, None]
    c0, c1, c2, c3 = c
    r = np.stack([-c0, 3 * h * c0 + c1, -3 * h * h * c0 - 2 * h * c1 - c2, ((c0 * h + c1) * h + c2) * h + c3])
    x = traj.breakpoints[-1] - traj.breakpoints[::-1]
    return JointTrajectory(x, r[:, ::-1])

"""Independent validation of a timed plan: limits, collisions and clearances, sampled densely.

:func:`validate_trajectory` trusts nothing the planner computed: it samples the final
:class:`JointTrajectory` every ``dt`` (1 ms) and checks

* joint positions inside [q_min, q_max], velocities and accelerations inside the timing limits
  (relative tolerance 1e-6; sampled and also exactly, from the cubic pieces' peaks), and the probe's Cartesian speed when a limit is set;
* that the robot is at rest at each scan configuration for the whole dwell;
* collisions with the margins of :mod:`planner.motion.collision`: every motion (maximal run of moving 1 ms
  samples) is certified as a continuous path by :meth:`CollisionWorld.certify_path` — configurations
  are checked (with shapes inflated by the world's resolution, 2 mm) often enough that no robot or tool
  point moves more than that resolution between two checks, so the margins hold over the continuous
  motion, not only at samples; the rest configurations are checked too;
* the true (uninflated) clearance to the object (exact FCL distance) at up to ``n_clearance`` (30) scan
  poses and ``n_clearance`` configurations spread over the motions, reported and checked against the
  margin (the certified collision checks above already guarantee the margin everywhere; these figures
  are the report's and an independent cross-check).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from .timing import Limits, probe_speeds_near
from .trajectory import interval_of, peak_abs

if TYPE_CHECKING:
    from planner.motion.collision import CollisionWorld
    from planner.motion.kinematics import ProbeKinematics
    from planner.motion.trajectory import JointTrajectory
    from robots.typing import ArrayLike

REL_TOL = 1e-6


@dataclass
class ValidationReport:
    """valid : every check passed. failures : human-readable list of what failed (empty when valid).
    Figures: max_velocity_ratio / max_acceleration_ratio / max_cartesian_speed (m/s) over the samples,
    min_object_clearance_motion (m, outside scan poses), min_object_clearance_scan (m), n_samples,
    n_collision_checks."""

    valid: bool
    failures: list
    max_velocity_ratio: float
    max_acceleration_ratio: float
    max_cartesian_speed: float | None
    min_object_clearance_motion: float
    min_object_clearance_scan: float
    n_samples: int
    n_collision_checks: int
    margin: float
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        def f(x):
            return None if x is None or not np.isfinite(x) else float(x)

        return {"valid": bool(self.valid), "failures": list(self.failures)[:50],
                "max_velocity_ratio": f(self.max_velocity_ratio), "max_acceleration_ratio": f(self.max_acceleration_ratio),
                "max_cartesian_speed_m_s": f(self.max_cartesian_speed),
                "min_object_clearance_motion_m": f(self.min_object_clearance_motion),
                "min_object_clearance_scan_m": f(self.min_object_clearance_scan),
                "n_samples": int(self.n_samples), "n_collision_checks": int(self.n_collision_checks),
                "margin_m": float(self.margin), **self.extra}

    @classmethod
    def from_dict(cls, d: dict) -> ValidationReport:
        """Inverse of :meth:`to_dict` (missing figures read as NaN: an old or partial file stays readable)."""
        def g(k):
            return np.nan if d.get(k) is None else float(d[k])

        known = {"valid", "failures", "max_velocity_ratio", "max_acceleration_ratio", "max_cartesian_speed_m_s",
                 "min_object_clearance_motion_m", "min_object_clearance_scan_m", "n_samples", "n_collision_checks",
                 "margin_m"}
        return cls(bool(d.get("valid", False)), [str(x) for x in d.get("failures", [])], g("max_velocity_ratio"),
                   g("max_acceleration_ratio"), None if d.get("max_cartesian_speed_m_s") is None
                   else float(d["max_cartesian_speed_m_s"]), g("min_object_clearance_motion_m"),
                   g("min_object_clearance_scan_m"), int(d.get("n_samples", 0)), int(d.get("n_collision_checks", 0)),
                   g("margin_m"), extra={k: v for k, v in d.items() if k not in known})


def _sample_times(duration: float, dt: float) -> np.ndarray:
    n = int(np.floor(duration / dt)) + 1
    t = np.arange(n) * dt
    if t[-1] < duration:
        t = np.append(t, duration)
    return t


@njit(cache=True)
def _piece_value(c, i, s, acc):  # pragma: no cover - compiled
    """acc[j] = piece i of the PPoly coefficients c (highest power first) at local time s: the power sum from the
    lowest power up, as the trajectory's compiled evaluation does it (bit for bit)."""
    k = c.shape[0]
    for j in range(acc.shape[0]):
        acc[j] = 0.0
    z = 1.0
    for kp in range(k):
        for j in range(acc.shape[0]):
            acc[j] = acc[j] + c[k - kp - 1, i, j] * z
        if kp < k - 1:
            z *= s


@njit(cache=True)
def _max_ratio(acc, lim, cur):  # pragma: no cover - compiled
    """max(cur, max_j |acc[j]| / lim[j]), NaN once any ratio (or cur) is NaN."""
    for j in range(acc.shape[0]):
        r = abs(acc[j]) / lim[j]
        if r != r or cur != cur:
            cur = np.nan
        elif r > cur:
            cur = r
    return cur


@njit(cache=True, error_model="numpy")
def _dense_kernel(x, c0, c1, c2, still, t, lo, hi, v, a, Q, V, moving):  # pragma: no cover - compiled
    """One pass over the sample times t: Q, V = positions and velocities (the trajectory's compiled evaluation
    bit for bit: same interval rule, same power sums), moving[m] = some |V[m, j]| > 1e-12; returns (samples
    outside [lo, hi], the first of them or -1, max |V| / v, max |A| / a), NaN when a ratio is NaN. On a piece
    with ``still[i]`` (all its velocity coefficients 0) the power sums are the constant term and zeros exactly:
    they are written without evaluating."""
    n = x.shape[0] - 1
    dof = c0.shape[2]
    k0 = c0.shape[0]
    acc = np.empty(dof)
    i = 0
    n_bad, first_bad = 0, -1
    vr, ar = -np.inf, -np.inf
    for m in range(t.shape[0]):
        tv = min(max(t[m], x[0]), x[n])
        i = interval_of(x, tv, i)
        if still[i]:
            out = False
            for j in range(dof):
                Q[m, j] = c0[k0 - 1, i, j]
                V[m, j] = 0.0
                if Q[m, j] < lo[j] or Q[m, j] > hi[j]:
                    out = True
            if out:
                if n_bad == 0:
                    first_bad = m
                n_bad += 1
            moving[m] = False
            vr = max(vr, 0.0)
            ar = max(ar, 0.0)
            continue
        s = tv - x[i]
        _piece_value(c0, i, s, acc)
        out = False
        for j in range(dof):
            Q[m, j] = acc[j]
            if acc[j] < lo[j] or acc[j] > hi[j]:
                out = True
        if out:
            if n_bad == 0:
                first_bad = m
            n_bad += 1
        _piece_value(c1, i, s, acc)
        mv = False
        for j in range(dof):
            V[m, j] = acc[j]
            if abs(acc[j]) > 1e-12:
                mv = True
        moving[m] = mv
        vr = _max_ratio(acc, v, vr)
        _piece_value(c2, i, s, acc)
        ar = _max_ratio(acc, a, ar)
    return n_bad, first_bad, vr, ar


def dense_samples(traj: JointTrajectory, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, v: np.ndarray,
                  a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(Q, V, moving, indices of the samples outside [lo, hi], max |V| / v, max |A| / a) at the finite sample
    times ``t`` (s): ``traj(t)``, ``traj(t, 1)``, ``np.any(np.abs(V) > 1e-12, axis=1)``, the samples with a
    joint below ``lo`` or above ``hi`` and the velocity and acceleration ratios of :func:`validate_trajectory`,
    in one compiled pass (the accelerations are not stored)."""
    t = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
    dof = traj.dof
    Q, V, moving = np.empty((t.size, dof)), np.empty((t.size, dof)), np.empty(t.size, bool)
    lo, hi, v, a = (np.ascontiguousarray(np.broadcast_to(np.asarray(y, float), (dof,))) for y in (lo, hi, v, a))
    c1 = traj.order_coefficients(1)
    still = np.all(c1 == 0, axis=(0, 2))
    n_bad, first, vr, ar = _dense_kernel(traj.breakpoints, traj.order_coefficients(0), c1, traj.order_coefficients(2),
                                         still, t, lo, hi, v, a, Q, V, moving)
    if n_bad == 0:
        bad = np.zeros(0, np.int64)
    elif n_bad == 1:
        bad = np.array([first], np.int64)
    else:
        bad = np.flatnonzero(np.any((Q < lo) | (Q > hi), axis=1))
    return Q, V, moving, bad, float(vr), float(ar)


def validate_trajectory(traj: JointTrajectory, world: CollisionWorld, lim: Limits, scan_times: ArrayLike,
                        scan_q: ArrayLike, dwell: float, jac: ProbeKinematics | None = None,
                        dt: float = 0.001, n_clearance: int = 30, near: Callable[[np.ndarray], np.ndarray] | None = None,
                        extra_rest: ArrayLike | None = None) -> ValidationReport:
    """Check ``traj`` against ``world`` and ``lim`` (see module docstring). ``extra_rest`` (k, 6): further
    configurations the robot stops at (home, approach points), checked and measured like the scan poses."""
    robot = world.robot
    failures: list[str] = []
    t = _sample_times(traj.duration, dt)
    lo, hi = np.asarray(robot.q_min), np.asarray(robot.q_max)
    Q, V, moving, bad, vr_s, ar_s = dense_samples(traj, t, lo - 1e-9, hi + 1e-9, lim.v, lim.a)
    if bad.size:
        failures.append(f"joint position limit exceeded at {bad.size} samples, first t = {t[bad[0]]:.3f} s")
    # sampled every dt, and exactly (peaks of the cubic pieces): the larger counts
    vr = float(max(vr_s, np.max(peak_abs(traj, 1) / lim.v)))
    ar = float(max(ar_s, np.max(peak_abs(traj, 2) / lim.a)))
    if vr > 1 + REL_TOL:
        failures.append(f"joint velocity reaches {vr:.4f} x its limit")
    if ar > 1 + REL_TOL:
        failures.append(f"joint acceleration reaches {ar:.4f} x its limit")
    cart = None
    if lim.cartesian_speed is not None and jac is not None:
        idx = np.flatnonzero(moving)
        cart = float(np.max(probe_speeds_near(jac, near, Q[idx], V[idx])[1], initial=0.0))
        if cart > lim.cartesian_speed * (1 + REL_TOL):
            failures.append(f"probe speed reaches {cart:.4f} m/s > limit {lim.cartesian_speed:.4f} m/s")
    # rest at each scan pose for the dwell
    scan_q = np.asarray(scan_q, float).reshape(-1, 6)
    scan_times = np.asarray(scan_times, float)
    for k, (ts, qk) in enumerate(zip(scan_times, scan_q)):
        tt = np.linspace(ts, ts + dwell, 11)
        err = float(np.max(np.abs(traj(tt) - qk)))
        vel = float(np.max(np.abs(traj(tt, 1))))
        if err > 1e-9 or vel > 1e-9:
            failures.append(f"scan {k}: not at rest at its configuration during the dwell (|dq| {err:.2e} rad)")
    n_checks, failure = _certify_motions(traj, world, t, moving)
    failures += [failure] if failure else []
    rest = np.vstack([scan_q, np.zeros((0, 6)) if extra_rest is None else np.asarray(extra_rest, float)])
    rest = rest if len(rest) else Q[:1]
    start = 0  # the rest configurations in order, batched (limits are the samples' check): the first collision
    while start < len(rest):
        k = world.configs_free(rest[start:])
        n_checks += len(rest) - start if k < 0 else k + 1
        if k < 0:
            break
        q = rest[start + k]
        if world.in_collision(q):
            failures.append(f"collision / margin violation {world.collisions(q, first_only=True)} at a rest configuration")
            break
        start += k + 1  # only outside the joint limits
    motion_cl, scan_cl = _clearances(world, t, Q, moving, scan_times, scan_q, dwell, n_clearance, extra_rest)
    if world.object is not None:
        if motion_cl < world.margin - 1e-9:
            failures.append(f"object clearance {motion_cl * 1e3:.2f} mm during motion < margin {world.margin * 1e3:.2f} mm")
        if scan_cl < world.margin - 1e-9:
            failures.append(f"object clearance {scan_cl * 1e3:.2f} mm at a scan pose < margin {world.margin * 1e3:.2f} mm")
    return ValidationReport(not failures, failures, vr, ar, cart, motion_cl, scan_cl, len(t), n_checks, world.margin,
                            extra={"dt_s": dt, "resolution_m": world.resolution})


def _certify_motions(traj: JointTrajectory, world: CollisionWorld, t: np.ndarray, moving: np.ndarray) -> tuple[int, str | None]:
    """(configurations checked, the first failure or None): every motion (maximal run of moving samples at times
    ``t``) certified as a continuous path (:meth:`CollisionWorld.certify_path`)."""
    n_checks = 0
    runs = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(np.int8), [0]])))
    for a, b in zip(runs[::2], runs[1::2]):
        ta, tb = t[max(a - 1, 0)], t[min(b, len(t) - 1)]
        ok, q_bad = world.certify_path(lambda u: traj(u), ta, tb, b - a + 2)
        n_checks += world.last_checks
        if not ok:
            assert q_bad is not None  # a failed certification returns the first bad configuration
            return n_checks, (f"collision / margin violation {world.collisions(q_bad, first_only=True) or 'joint limit'} "
                              f"between t = {ta:.3f} and {tb:.3f} s")
    return n_checks, None


def motion_free(traj: JointTrajectory, world: CollisionWorld, dt: float = 0.001) -> bool:
    """True when ``traj`` stays inside the joint limits at every ``dt`` sample and every motion is certified
    collision-free (the position and collision checks of :func:`validate_trajectory`, without the rest)."""
    t = _sample_times(traj.duration, dt)
    Q = traj(t)
    if np.any((Q < np.asarray(world.robot.q_min) - 1e-9) | (Q > np.asarray(world.robot.q_max) + 1e-9)):
        return False
    moving = np.any(np.abs(traj(t, 1)) > 1e-12, axis=1)
    if _certify_motions(traj, world, t, moving)[1] is not None:
        return False
    return bool(moving[:2].any()) or not world.in_collision(Q[0])  # a motion from t[0] on has certified Q[0]


def _clearances(world, t, Q, moving, scan_times, scan_q, dwell: float, n_clearance: int, extra_rest):
    """(motion, scan) true clearance (m) to the object: at up to ``n_clearance`` scan poses, and at up to
    ``n_clearance`` samples spread over the motions plus the ``extra_rest`` stops (approach points, home)."""
    pick_scan = np.unique(np.linspace(0, len(scan_q) - 1, min(n_clearance, len(scan_q))).astype(int)) \
        if len(scan_q) else np.zeros(0, int)
    scan_cl = world.min_object_clearance(scan_q[pick_scan])
    in_scan = np.zeros(len(t), bool)  # ts - 1e-9 <= t <= ts + dwell + 1e-9 for some scan (t is increasing)
    starts = np.searchsorted(t, np.asarray(scan_times, float) - 1e-9, side="left")
    ends = np.searchsorted(t, np.asarray(scan_times, float) + dwell + 1e-9, side="right")
    for a, b in zip(starts, ends):
        in_scan[a:b] = True
    motion_idx = np.flatnonzero(moving & ~in_scan)
    pick = motion_idx[np.linspace(0, len(motion_idx) - 1, min(n_clearance, len(motion_idx))).astype(int)] \
        if len(motion_idx) else np.zeros(0, int)
    stops = np.zeros((0, Q.shape[1])) if extra_rest is None else np.asarray(extra_rest, float).reshape(-1, Q.shape[1])
    motion_cl = world.min_object_clearance(np.vstack([Q[pick], stops]))
    return motion_cl, scan_cl

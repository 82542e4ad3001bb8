"""Re-validation of a plan before anything is exported: a plan file is input, not trusted.

:func:`plan_problems` lists what makes a plan unsafe to hand to a controller, from the plan
alone (no collision world needed): the validation flag and failures recorded by the planner,
the acquisition dwell (finite, >= 0), scan times (finite, non-decreasing, one per scan pose),
every planned joint vector and the whole trajectory inside the robot's joint limits (exact
peaks of the cubic pieces), joint velocities and accelerations inside the robot's own limits,
and the home / approach record: the trajectory starts and ends at rest at home and passes every
approach point (inside the limits) before and after its scan; a plan without it (made before
approaches along the beam existed) is not exported.
:func:`plan_reasons` gives the same list as :class:`planner.losses.Reason` (each problem's
:class:`planner.losses.Infeasibility` kind with its message).
:func:`check_exportable` raises with that list; the RAPID writer, the waypoint export and
``oct6d check --plan`` use it.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import PlanInputError, bad_input
from .losses import Infeasibility, Reason

if TYPE_CHECKING:
    from planner.plan import CoveragePlan
    from robots.robot import Robot

#: Relative tolerance on the robot's joint limits (positions: absolute 1e-9 rad).
LIMIT_RTOL = 1e-6


def _range_of(traj, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) per joint of ``traj``'s derivative of ``order`` over its whole duration (exact for cubics)."""
    from .motion.trajectory import peak_abs

    if order > 0:
        peak = peak_abs(traj, order)
        return -peak, peak
    c = traj.coefficients
    h = np.diff(traj.breakpoints)[:, None] * np.ones((1, traj.dof))
    a, b, cc = 3 * c[0], 2 * c[1], c[2]  # the derivative of each cubic piece, per joint
    disc = np.sqrt(np.maximum(b * b - 4 * a * cc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = [np.where(np.abs(a) > 1e-300, (-b + sgn * disc) / (2 * a), np.where(np.abs(b) > 1e-300, -cc / b, 0.0))
                 for sgn in (-1, 1)]
    values = [((c[0] * t + c[1]) * t + c[2]) * t + c[3]
              for t in [np.zeros_like(h), h, *[np.clip(np.nan_to_num(r), 0, h) for r in roots]]]
    lo, hi = np.min(values, axis=(0, 1)), np.max(values, axis=(0, 1))
    return lo, hi


def _deg(v) -> str:
    return f"{math.degrees(float(v)):.1f} deg"


def _joint_problems(plan, robot) -> list[Reason]:
    out = []
    lo, hi = np.asarray(robot.q_min, float), np.asarray(robot.q_max, float)
    for pid in plan.order:
        q = plan.patch(pid).q
        if q is None or np.shape(q) != (6,) or not np.all(np.isfinite(q)):
            out.append(Reason(Infeasibility.NO_JOINT_SOLUTION, f"patch {pid}: no finite joint solution"))
            continue
        for j in np.flatnonzero((np.asarray(q) < lo - 1e-9) | (np.asarray(q) > hi + 1e-9)):
            out.append(Reason(Infeasibility.PATCH_JOINT_LIMITS, f"patch {pid}: joint {j + 1} at {_deg(q[j])} is "
                              f"outside its limits [{_deg(lo[j])}, {_deg(hi[j])}]"))
    return out


def _trajectory_problems(plan, robot) -> list[Reason]:
    traj = plan.trajectory
    out: list[Reason] = []
    if traj is None:
        if len(plan.order) > 1:
            out.append(Reason(Infeasibility.NO_TRAJECTORY, "the plan has several scan poses but no trajectory"))
        return out
    tmin, tmax = _range_of(traj, 0)
    lo, hi = np.asarray(robot.q_min, float), np.asarray(robot.q_max, float)
    for j in np.flatnonzero((tmin < lo - 1e-9) | (tmax > hi + 1e-9)):
        out.append(Reason(Infeasibility.TRAJECTORY_JOINT_LIMITS, f"the trajectory moves joint {j + 1} to "
                          f"[{_deg(tmin[j])}, {_deg(tmax[j])}], outside its limits [{_deg(lo[j])}, {_deg(hi[j])}]"))
    for order, limit, what, kind in ((1, robot.v_max, "velocity", Infeasibility.VELOCITY_LIMIT),
                                     (2, robot.a_max, "acceleration", Infeasibility.ACCELERATION_LIMIT)):
        ratio = float(np.max(_range_of(traj, order)[1] / np.asarray(limit, float)))
        if ratio > 1 + LIMIT_RTOL:
            out.append(Reason(kind, f"the trajectory's joint {what} reaches {ratio:.3f} x the robot's limit"))
    return out


def _timing_problems(plan) -> list[Reason]:
    out = []
    dwell = plan.dwell
    if not (isinstance(dwell, (int, float)) and math.isfinite(dwell) and dwell >= 0):
        out.append(Reason(Infeasibility.DWELL, f"the acquisition dwell is {dwell} s (it must be a finite time >= 0 s)"))
    st = np.asarray(plan.scan_times, float)
    if st.shape != (len(plan.order),):
        out.append(Reason(Infeasibility.SCAN_TIMES, f"{st.size} scan times for {len(plan.order)} scan poses"))
    elif not np.all(np.isfinite(st)) or np.any(np.diff(st) < 0) or (st.size and st[0] < 0):
        out.append(Reason(Infeasibility.SCAN_TIMES, "the scan times are not finite, non-negative and non-decreasing"))
    return out


def _approach_problems(plan, robot) -> list[Reason]:
    ap, traj = plan.approach, plan.trajectory
    if ap is None:
        return [Reason(Infeasibility.NO_APPROACH_RECORD, "the plan has no home / approach record (it was made "
                       "before scan poses were approached along the beam)")]
    n = len(plan.order)
    if np.shape(ap.q) != (n, 6) or np.shape(ap.arrive) != (n,) or np.shape(ap.leave) != (n,):
        return [Reason(Infeasibility.APPROACH_RECORD_SHAPE,
                       f"the approach record does not have one row per scan pose ({n})")]
    lo, hi = np.asarray(robot.q_min, float) - 1e-9, np.asarray(robot.q_max, float) + 1e-9
    Q = np.vstack([ap.home, ap.q])
    out = [Reason(Infeasibility.APPROACH_JOINT_LIMITS,
                  f"the home or an approach point is outside the joint limits (row {int(i)})")
           for i in np.flatnonzero(np.any((Q < lo) | (Q > hi), axis=1))[:1]]
    if traj is None:
        return [*out, Reason(Infeasibility.NO_TRAJECTORY, "the plan has an approach record but no trajectory")]
    ends = [(0.0, ap.home), (traj.duration, ap.home)]
    stops = ends + [(t, q) for t, q in zip(ap.arrive, ap.q)] + [(t, q) for t, q in zip(ap.leave, ap.q)]
    if any(np.abs(traj(t) - q).max() > 1e-6 for t, q in stops) or any(np.abs(traj(t, 1)).max() > 1e-6 for t, _ in ends):
        out.append(Reason(Infeasibility.OFF_HOME_OR_APPROACH,
                          "the trajectory does not start and end at rest at home, or misses an approach point"))
    return out


def plan_problems(plan: CoveragePlan, robot: Robot | None = None) -> list[str]:
    """What makes ``plan`` unsafe to export (empty when it may be exported); see the module docstring."""
    return [r.message for r in plan_reasons(plan, robot)]


def plan_reasons(plan: CoveragePlan, robot: Robot | None = None) -> list[Reason]:
    """:func:`plan_problems` as :class:`planner.losses.Reason`: each problem's kind with its message."""
    from robots import load_robot

    from .plan import CoveragePlan

    if not isinstance(plan, CoveragePlan):
        raise bad_input(PlanInputError, "plan", type(plan).__name__, "pass a planner.CoveragePlan")
    robot = robot or load_robot(plan.robot)
    out = []
    if not plan.valid:
        fails = [] if plan.validation is None else list(plan.validation.failures)[:3]
        detail = ": " + "; ".join(fails) if fails else " (no passed validation recorded)"
        out.append(Reason(Infeasibility.VALIDATION_FAILED, "the plan failed its validation" + detail))
    return (out + _timing_problems(plan) + _joint_problems(plan, robot) + _trajectory_problems(plan, robot)
            + _approach_problems(plan, robot))


def check_exportable(plan: CoveragePlan, robot: Robot | None = None) -> None:
    """Raise PlanInputError naming every problem of :func:`plan_problems`; return None for an exportable plan."""
    problems = plan_problems(plan, robot)
    if problems:
        raise bad_input(PlanInputError, "plan", "; ".join(problems[:6]),
                        "this plan is not exported to a robot; re-plan it with planner.plan_coverage (oct6d plan)")

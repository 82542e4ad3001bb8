"""The cycle of a plan, part by part: home, transitions, the approach / retract along the beam, acquisition.

:func:`cycle_parts` reads a :class:`planner.plan.CoveragePlan` and its ``approach`` record
(:class:`planner.motion.approach.Approach`) and splits the cycle time into the transitions (home ->
approach points -> home), the descents along the beam, the dwells and the retracts. Each scan's approach
/ retract segment is re-checked on the plan's own trajectory (:func:`planner.motion.approach.scan_line_problems`:
it passes the approach point ``distance`` back along the beam and the OCT origin stays on the beam line),
so a plan read from a file gets its segments checked, not trusted.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from .motion.approach import scan_line_problems
from .motion.kinematics import ProbeKinematics

if TYPE_CHECKING:
    from robots.robot import Robot

    from .plan import CoveragePlan


@dataclass(frozen=True)
class BeamSegment:
    """The approach / retract of one planned patch: id, order (1-based visiting rank), arrive_s (at the
    approach point), scan_s (at the scan pose), leave_s (back at the approach point), approach_s and
    retract_s (their durations, s), valid (the segment checks out on the trajectory), problems (why not)."""

    id: int
    order: int
    arrive_s: float
    scan_s: float
    leave_s: float
    approach_s: float
    retract_s: float
    valid: bool
    problems: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {**asdict(self), "problems": list(self.problems)}


@dataclass(frozen=True)
class CycleParts:
    """The cycle time (s) split: transitions_s + approach_s + acquisition_s + retract_s = cycle_s.

    home_rad : (6,) where the motion starts and ends, None for a plan without an approach record (then every
    motion counts as transitions and ``segments`` is empty); distance_m : the approach distance along the beam.
    """

    cycle_s: float
    transitions_s: float
    approach_s: float
    acquisition_s: float
    retract_s: float
    home_rad: tuple[float, ...] | None
    distance_m: float | None
    segments: tuple[BeamSegment, ...]

    @property
    def segments_valid(self) -> int:
        return sum(s.valid for s in self.segments)


def _segments(plan: CoveragePlan, robot: Robot, dt: float) -> tuple[BeamSegment, ...]:
    ap, traj = plan.approach, plan.trajectory
    assert ap is not None and traj is not None
    probe = ProbeKinematics(robot, np.asarray(plan.tool["H_og"], float))
    out = []
    for k, (pid, ts, H) in enumerate(zip(plan.order, np.asarray(plan.scan_times, float), plan.scan_poses())):
        problems = scan_line_problems(traj, ap, k, ts, plan.dwell, H, probe, dt)
        a, b = float(ap.arrive[k]), float(ap.leave[k])
        out.append(BeamSegment(int(pid), k + 1, a, float(ts), b, float(ts) - a, b - float(ts) - plan.dwell,
                               not problems, tuple(problems)))
    return tuple(out)


def cycle_parts(plan: CoveragePlan, robot: Robot, dt: float = 0.001) -> CycleParts:
    """The cycle of ``plan`` split into its parts (see the module docstring); segments sampled every ``dt`` s."""
    cycle = float(plan.cycle_time)
    acq = len(plan.order) * float(plan.dwell)
    ap = plan.approach
    shaped = ap is not None and np.shape(ap.q) == (len(plan.order), 6) and np.shape(ap.arrive) == (len(plan.order),) \
        and np.shape(ap.leave) == (len(plan.order),)
    if ap is None or plan.trajectory is None or not shaped:
        home = None if ap is None else tuple(float(x) for x in ap.home)
        return CycleParts(cycle, cycle - acq, 0.0, acq, 0.0, home, None if ap is None else float(ap.distance), ())
    segs = _segments(plan, robot, dt)
    down = float(sum(s.approach_s for s in segs))
    up = float(sum(s.retract_s for s in segs))
    return CycleParts(cycle, cycle - acq - down - up, down, acq, up, tuple(float(x) for x in ap.home),
                      float(ap.distance), segs)

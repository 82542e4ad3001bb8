"""Approach and retract along the beam, and the home configuration the motion starts and ends at.

A planned motion starts at rest at the home configuration, and for every scan pose in turn it
moves (a certified joint-space transition) to the pose's approach point, ``distance`` back along
the beam (the OCT frame's -z axis: same orientation, the OCT origin ``distance`` further from the
surface), descends in a straight line along the beam to the scan pose, dwells for the acquisition
and retracts along the same line to the approach point; after the last scan it returns home.

The line is sampled every ``step`` (2 mm by default); each sample is solved by IK on the scan
pose's own arm configuration (the solution nearest the previous sample, never a branch change:
the controller's ``MoveL`` with ``ConfL \\On`` keeps it too). A line that leaves the reach,
passes near a singularity, switches configuration or collides loses its patch, with the offset
along the beam and the colliding pair as evidence. The timed trajectory goes through every
sample, so the OCT origin stays on the line within :data:`STRAIGHT_TOL`;
:func:`beam_move_failures` checks that and the rest of the sequence on the final trajectory.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PlanInputError, bad_input
from ..losses import Loss, LossReason
from .kinematics import ProbeKinematics

if TYPE_CHECKING:
    from planner.motion.collision import CollisionWorld
    from planner.motion.trajectory import JointTrajectory
    from robots.robot import Robot
    from robots.tool import Tool
    from robots.typing import ArrayLike

#: Default distance (m) of the approach point back along the beam, and the line's sampling step (m).
DEFAULT_APPROACH_DISTANCE = 0.02
DEFAULT_LINE_STEP = 0.002
#: Largest joint change (rad) between two line samples on one arm configuration.
MAX_JOINT_STEP = 0.15
#: Largest distance (m) of the OCT origin from the beam line, and tool rotation (rad), on approach / retract.
STRAIGHT_TOL = 5e-5
ORIENTATION_TOL = 1e-3


@dataclass(frozen=True)
class BeamLine:
    """The joint path of one approach: q (m, 6) rad from the scan configuration (row 0) back to the approach
    configuration (last row); offsets (m,) m back along the beam of each row."""

    q: np.ndarray
    offsets: np.ndarray

    @property
    def approach(self) -> np.ndarray:
        return self.q[-1]


@dataclass
class Approach:
    """The motion around the scan poses of a plan (rows in visiting order, ``plan.order``).

    home : (6,) rad, where the trajectory starts and ends, at rest.
    distance : m, length of every approach / retract along the beam.
    q : (n, 6) rad, approach configurations (the scan pose moved ``distance`` back along the beam).
    arrive : (n,) s, the robot reaches the approach point (then descends to the scan pose).
    leave : (n,) s, the robot is back at the approach point after the retract.
    """

    home: np.ndarray
    distance: float
    q: np.ndarray
    arrive: np.ndarray
    leave: np.ndarray

    def to_dict(self) -> dict:
        return {"home": np.asarray(self.home, float).tolist(), "distance": float(self.distance),
                "q": np.asarray(self.q, float).tolist(), "arrive": np.asarray(self.arrive, float).tolist(),
                "leave": np.asarray(self.leave, float).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Approach:
        return cls(np.asarray(d["home"], float).reshape(6), float(d["distance"]),
                   np.asarray(d["q"], float).reshape(-1, 6), np.asarray(d["arrive"], float).reshape(-1),
                   np.asarray(d["leave"], float).reshape(-1))


def check_home(robot: Robot, world: CollisionWorld, home: ArrayLike) -> np.ndarray:
    """``home`` (6,) rad as an array, refused when outside the joint limits or in collision (naming the pair)."""
    q = np.asarray(home, float).reshape(-1)
    if q.shape != (robot.n,) or not np.all(np.isfinite(q)):
        raise bad_input(PlanInputError, "home", np.asarray(home).tolist(), f"give {robot.n} finite joint angles (rad)")
    out = np.flatnonzero((q < robot.q_min - 1e-9) | (q > robot.q_max + 1e-9))
    if out.size:
        j = int(out[0])
        raise bad_input(PlanInputError, "home", np.degrees(q).round(2).tolist(),
                        f"joint {j + 1} at {np.degrees(q[j]):.1f} deg is outside its limits [{np.degrees(robot.q_min[j]):.1f}, "
                        f"{np.degrees(robot.q_max[j]):.1f}] deg; give a home inside the limits (deg in the cell file)")
    hit = world.collisions(q, first_only=True)
    if hit:
        raise bad_input(PlanInputError, "home", np.degrees(q).round(2).tolist(),
                        f"{hit[0][0]} vs {hit[0][1]} collide there (margins included); give a home clear of the cell "
                        "and the object ([controller] home_deg in the cell file, or ApproachSettings(home=...))")
    return q


def line_poses(H_scan: ArrayLike, distance: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (m,) m, poses (m, 4, 4)): the scan pose moved 0 .. ``distance`` back along its beam (-z)."""
    H_scan = np.asarray(H_scan, float)
    n = max(2, int(np.ceil(distance / step - 1e-9)) + 1)
    s = np.linspace(0.0, distance, n)
    H = np.repeat(H_scan[None], n, axis=0)
    H[:, :3, 3] = H_scan[:3, 3] - s[:, None] * H_scan[:3, 2]
    return s, H


def _solutions(robot, tool, H) -> list[np.ndarray]:
    """IK solutions (k, 6) inside the joint limits of each pose of ``H``."""
    if getattr(robot, "opw", None) is not None:
        res = robot.ik_batch(H, tool=tool)
        return [res.q[i, :int(res.count[i])] for i in range(len(H))]
    return [robot.ik(h, tool=tool).solutions for h in H]


def _line_joints(robot, tool, H, q_scan, offsets, singular_threshold: float):
    """(q (m, 6), None) on the scan configuration's branch, or (None, what failed in words): the first pose back
    along the beam out of reach, off the branch (a joint step above MAX_JOINT_STEP) or near a singularity."""
    from .reach import inverse_conditions

    out = [np.asarray(q_scan, float)]
    stop = None  # (pose index, reason) of the first pose out of reach or off the branch
    for i, sols in enumerate(_solutions(robot, tool, H[1:]), start=1):
        back = f"{1000 * offsets[i]:.1f} mm back along the beam"
        if len(sols) == 0:
            stop = i, f"out of reach or outside the joint limits {back}"
            break
        jump = np.abs(np.asarray(sols) - out[-1]).max(axis=1)
        k = int(np.argmin(jump))
        if jump[k] > MAX_JOINT_STEP:
            stop = i, f"the arm would change configuration {back} (joint step {np.degrees(jump[k]):.1f} deg)"
            break
        out.append(np.asarray(sols[k], float))
    singular = np.flatnonzero(inverse_conditions(robot, np.array(out[1:]).reshape(-1, 6), robot.flange_frame)
                              < singular_threshold)
    if singular.size:  # poses before any stop: the first failure along the line
        return None, f"the arm passes near a singularity {1000 * offsets[int(singular[0]) + 1]:.1f} mm back along the beam"
    if stop is not None:
        return None, stop[1]
    return np.array(out), None


def _polyline(Q: np.ndarray):
    """u in [0, len(Q) - 1] -> joint-linear interpolation of the rows of Q."""
    def fn(u):
        u = np.asarray(u, float)
        i = np.clip(np.floor(u).astype(int), 0, len(Q) - 2)
        f = (u - i)[:, None]
        return Q[i] * (1 - f) + Q[i + 1] * f

    return fn


def beam_line(world: CollisionWorld, tool: Tool, q_scan: ArrayLike, H_scan: ArrayLike, distance: float, step: float = DEFAULT_LINE_STEP,
              singular_threshold: float = 0.01) -> tuple[BeamLine | None, Loss | None]:
    """The certified approach line of one scan pose (see the module docstring): (line, None) or (None, loss)."""
    robot = world.robot
    offsets, H = line_poses(H_scan, distance, step)
    Q, why = _line_joints(robot, tool, H, q_scan, offsets, singular_threshold)
    if Q is None:
        return None, Loss(LossReason.APPROACH, str(why))
    ok, q_bad = world.certify_path(_polyline(Q), 0.0, float(len(Q) - 1), 4 * len(Q))
    if not ok:
        assert q_bad is not None  # a failed certification returns the first bad configuration
        k = int(np.argmin(np.abs(Q - q_bad).max(axis=1)))
        hit = world.collisions(q_bad, first_only=True)
        pair = (str(hit[0][0]), str(hit[0][1])) if hit else None
        what = f"{pair[0]} vs {pair[1]}" if pair else "a collision"
        return None, Loss(LossReason.APPROACH, f"{what} {1000 * offsets[k]:.1f} mm back along the beam", pair=pair)
    return BeamLine(Q, offsets), None


class LineCache:
    """:func:`beam_line` with fixed settings, each scan pose's result kept: the candidates stage certifies the line
    of a patch's best pose and the approach stage asks for it again."""

    def __init__(self, world: CollisionWorld, tool: Tool, distance: float, step: float, singular_threshold: float):
        self._world, self._tool = world, tool
        self._distance, self._step, self._singular = float(distance), float(step), float(singular_threshold)
        self._done: dict[bytes, tuple[BeamLine | None, Loss | None]] = {}

    def __call__(self, q_scan: ArrayLike, H_scan: ArrayLike) -> tuple[BeamLine | None, Loss | None]:
        q, H = np.asarray(q_scan, float), np.asarray(H_scan, float)
        key = q.tobytes() + H.tobytes()
        if key not in self._done:
            self._done[key] = beam_line(self._world, self._tool, q, H, self._distance, self._step, self._singular)
        return self._done[key]


def _line_errors(probe: ProbeKinematics, Q, H_scan) -> tuple[float, float, float]:
    """(largest distance from the beam line (m), largest rotation (rad), largest offset back along it (m))."""
    local = np.linalg.inv(H_scan) @ probe.poses(Q)
    lateral = float(np.max(np.linalg.norm(local[:, :2, 3], axis=1)))
    c = np.clip((np.trace(local[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    return lateral, float(np.max(np.arccos(c))), float(np.max(-local[:, 2, 3]))


def scan_line_problems(traj: JointTrajectory, ap: Approach, k: int, scan_time: float, dwell: float, H_scan: ArrayLike,
                       probe: ProbeKinematics, dt: float = 0.001) -> list[str]:
    """What is wrong with the approach / retract of the ``k``-th scan of a timed trajectory (empty when right): the
    approach and retract times enclose the scan, the trajectory passes the approach configuration (``distance``
    back along the beam) before and after it, and the OCT origin (``probe``: the OCT frame on the robot's flange,
    ``ProbeKinematics(robot, H_og)``) stays on the beam line (within STRAIGHT_TOL, orientation within
    ORIENTATION_TOL) while descending and retracting, sampled every ``dt`` s."""
    a, b, ts, T = float(ap.arrive[k]), float(ap.leave[k]), float(scan_time), traj.duration
    if not (0.0 <= a < ts and ts + dwell < b <= T):
        return [f"approach / retract times {a:.3f}, {b:.3f} s do not enclose its scan at {ts:.3f} s"]
    out = []
    if max(np.abs(traj(a) - ap.q[k]).max(), np.abs(traj(b) - ap.q[k]).max()) > 1e-9:
        out.append("the trajectory misses its approach configuration")
    H_scan = np.asarray(H_scan, float)
    end = np.linalg.inv(H_scan) @ probe.poses(ap.q[k][None])[0]
    if np.abs(end[:3, 3] - [0.0, 0.0, -ap.distance]).max() > 1e-6:
        out.append(f"the approach point is not {1000 * ap.distance:.1f} mm back along the beam")
    t = np.concatenate([np.arange(a, ts, dt), [ts], np.arange(ts + dwell, b, dt), [b]])
    lateral, rot, back = _line_errors(probe, traj(t), H_scan)
    if lateral > STRAIGHT_TOL or rot > ORIENTATION_TOL or back > ap.distance + STRAIGHT_TOL:
        out.append(f"the approach / retract leaves the beam line ({1e3 * lateral:.3f} mm off it, "
                   f"tool turned {np.degrees(rot):.3f} deg)")
    return out


def beam_move_failures(traj: JointTrajectory, ap: Approach, scan_times: ArrayLike, dwell: float, H_scans: ArrayLike, robot: Robot, H_og: ArrayLike,
                       dt: float = 0.001) -> list[str]:
    """What is wrong with the home / approach / retract sequence of a timed trajectory (empty when right):
    starts and ends at rest at home, and every scan's :func:`scan_line_problems`."""
    out = []
    T = traj.duration
    probe = ProbeKinematics(robot, H_og)
    for name, t_end in (("start", 0.0), ("end", T)):
        if np.abs(traj(t_end) - ap.home).max() > 1e-9 or np.abs(traj(t_end, 1)).max() > 1e-9:
            out.append(f"the trajectory does not {name} at rest at the home configuration")
    for k, (ts, H_scan) in enumerate(zip(np.asarray(scan_times, float), np.asarray(H_scans, float))):
        out += [f"scan {k}: {p}" for p in scan_line_problems(traj, ap, k, ts, dwell, H_scan, probe, dt)]
    return out

"""Reachability: the robot poses of every patch's pose set, the choice among them, and why a patch has none.

The poses of a patch come from :mod:`planner.coverage.poseset` (turns about the beam, tilts,
standoff shifts). Each is solved by closed-form IK (all 8 OPW branches and every +-2 pi copy inside
the limits; arms without closed-form IK get one numerical solution per pose); solutions are dropped:

1. **joint limit** — handled by the IK itself (it returns only solutions inside the limits);
2. **singular** — configurations whose Jacobian is ill-conditioned: the flange Jacobian with its
   linear rows divided by ``SINGULAR_LENGTH`` (0.3 m, the arm's scale) has an inverse condition
   number sigma_min / sigma_max below ``singular_threshold`` (default 0.01; for the IRB 120 this
   flags |q5| below ~2.8 deg at the wrist singularity, and the stretched / folded elbow);
3. **collision** — configurations the :class:`planner.motion.collision.CollisionWorld` rejects (margins
   included).

The rest are ranked by one score (:func:`pose_score`) and checked for collision best first, until
``keep`` are free: the best is the patch's choice, the others are the runner-ups the ordering may
pick instead (transition cost). A patch left with no candidate gets a :class:`planner.losses.Loss`
taken over its whole pose set: out of reach (no IK branch for any pose; with how far the flange
target lies beyond the arm's reach), joint limit, singular, or collision (the pair of bodies that
collides in most of the poses).

The score of a candidate (higher is better, each term in [0, 1]) is

    score = 1.0 * joint_margin + 1.0 * manipulability + 0.5 * incidence + 0.25 * fov_term - 0.25 * shift_term

joint_margin : smallest distance of a joint to its limits / (a quarter of its range), clipped to 1;
manipulability : inverse condition number / 0.1, clipped to 1;
incidence : cos(tilt) of the beam against the footprint normal (head-on is best);
fov_term : scan field / largest field (bigger volumes first); shift_term : |standoff shift| / 1 mm.
Clearance is a constraint (the collision margins), and the transition cost is left to the ordering,
which chooses among the ``keep`` best candidates of every patch.
"""
from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from robots.transforms import make_pose

from ..coverage.poseset import ScanPose
from ..errors import PlanInputError, bad_input
from ..losses import Loss, LossReason

if TYPE_CHECKING:
    from planner.coverage.patch import Patch
    from planner.motion.collision import CollisionWorld
    from robots.robot import Robot
    from robots.tool import Tool
    from robots.typing import ArrayLike

SINGULAR_LENGTH = 0.3
DEFAULT_SINGULAR_THRESHOLD = 0.01
DEFAULT_N_ANGLES = 7
#: collision-free candidates kept per patch (the choice and its runner-ups for the ordering)
DEFAULT_KEEP = 4


def branch_flags(values: ArrayLike, name: str) -> tuple[int, int, int]:
    """The three OPW branch flags (shoulder, elbow, wrist) of ``values``; PlanInputError unless there are three."""
    flags = [int(b) for b in np.ravel(values)]
    if len(flags) != 3:
        raise bad_input(PlanInputError, name, flags, "give the three OPW branch flags (shoulder, elbow, wrist)")
    return flags[0], flags[1], flags[2]


@dataclass(frozen=True, eq=False)
class PlannedPose:
    """The robot's pose for one patch: where the arm is and how the OCT is set.

    joints : (6,) joint angles (rad).
    branch : OPW branch flags (shoulder, elbow, wrist), each 0 or 1.
    turn : rotation about the beam (rad) applied to the patch's nominal pose.
    fov : side (m) of the square scan field the OCT acquires at this pose (the acquisition hook
        passes it to the OCT software).
    H_o_rw : (4, 4) the OCT-frame pose in RW that ``joints`` reach.
    inverse_condition : sigma_min / sigma_max of the scaled flange Jacobian (see module docstring).
    tilt : angle (rad) of the beam off the patch's nominal beam (0: along the inward normal).
    shift : standoff shift (m) along the beam from the nominal depth offset (+: further from the surface).
    score : the candidate's score (see module docstring).
    """

    joints: np.ndarray
    branch: tuple[int, int, int]
    turn: float
    fov: float
    H_o_rw: np.ndarray
    inverse_condition: float
    tilt: float = 0.0
    shift: float = 0.0
    score: float = float("nan")

    def to_dict(self) -> dict:
        return {"joints": np.asarray(self.joints, float).tolist(), "branch": [int(b) for b in self.branch],
                "turn": float(self.turn), "fov": float(self.fov), "H_o_rw": np.asarray(self.H_o_rw, float).tolist(),
                "inverse_condition": float(self.inverse_condition), "tilt": float(self.tilt),
                "shift": float(self.shift), "score": float(self.score)}

    @classmethod
    def from_dict(cls, d: dict) -> PlannedPose:
        return cls(np.asarray(d["joints"], float), branch_flags(d["branch"], "pose.branch"), float(d["turn"]),
                   float(d["fov"]), np.asarray(d["H_o_rw"], float), float(d["inverse_condition"]),
                   float(d.get("tilt", 0.0)), float(d.get("shift", 0.0)), float(d.get("score", np.nan)))


@dataclass
class Candidates:
    """Collision-free robot candidates of one patch, best first.

    q : (k, 6) joint vectors (rad); configs : (k, 3) int8 OPW branch flags (shoulder, elbow, wrist);
    angles : (k,) turn about the beam (rad); H_o_rw : (k, 4, 4) poses; conditioning : (k,) inverse
    condition number; tilt, shift, score : (k,) see :class:`PlannedPose`; fov : scan field side (m).
    loss : None when k > 0, else why not; counts : poses / solutions left after each stage.
    """

    q: np.ndarray
    configs: np.ndarray
    angles: np.ndarray
    H_o_rw: np.ndarray
    conditioning: np.ndarray
    loss: Loss | None
    counts: dict
    fov: float = 0.010
    tilt: np.ndarray | None = None
    shift: np.ndarray | None = None
    score: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.q)
        if (n == 0) != (self.loss is not None):
            raise ValueError(f"Candidates with {n} poses and loss {self.loss!r}: a loss is given exactly when "
                             "there is no candidate")
        self.tilt = np.zeros(n) if self.tilt is None else self.tilt
        self.shift = np.zeros(n) if self.shift is None else self.shift
        self.score = np.full(n, np.nan) if self.score is None else self.score

    def __len__(self):
        return len(self.q)

    def pose(self, k: int) -> PlannedPose:
        """Candidate ``k`` as a :class:`PlannedPose`."""
        assert self.tilt is not None and self.shift is not None and self.score is not None  # set in __post_init__
        return PlannedPose(self.q[k].copy(), branch_flags(self.configs[k], "configs"), float(self.angles[k]),
                           float(self.fov), self.H_o_rw[k].copy(), float(self.conditioning[k]), float(self.tilt[k]),
                           float(self.shift[k]), float(self.score[k]))


def inverse_condition(robot: Robot, q: ArrayLike, frame: str = "flange") -> float:
    """sigma_min / sigma_max of the frame Jacobian with linear rows divided by SINGULAR_LENGTH."""
    J = robot.jacobian(q, frame)
    J[:3] /= SINGULAR_LENGTH
    s = np.linalg.svd(J, compute_uv=False)
    return float(s[-1] / s[0])


def inverse_conditions(robot: Robot, Q: ArrayLike, frame: str = "flange") -> np.ndarray:
    """(N,) :func:`inverse_condition` of each configuration Q (N, n), the same values: the same Jacobians, their
    singular values in one batched call."""
    import pinocchio as pin

    Q = robot.check_q(np.atleast_2d(np.asarray(Q, float)))
    if not len(Q):
        return np.zeros(0)
    model, data, fid = robot.model, robot.create_data(), robot.frame_id(frame)
    J = np.stack([pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED) for q in Q])
    J[:, :3] /= SINGULAR_LENGTH
    s = np.linalg.svd(J, compute_uv=False)
    return s[:, -1] / s[:, 0]


def rotation_samples(tolerance: float, n_angles: int) -> np.ndarray:
    """Rotations (rad) about the beam within +-tolerance: 0 first, then symmetric pairs (the single-normal
    pose set: no symmetric turns, no tilt)."""
    if n_angles < 1:
        raise bad_input(PlanInputError, "n_angles", n_angles, "sample at least one rotation about the beam")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise bad_input(PlanInputError, "patch.rot_tolerance", tolerance, "a rotation tolerance is >= 0 rad")
    if tolerance == 0 or n_angles == 1:
        return np.zeros(1)
    if tolerance >= np.pi:
        return np.remainder(np.arange(n_angles) * (2 * np.pi / n_angles) + np.pi, 2 * np.pi) - np.pi
    k = (n_angles - 1) // 2
    side = np.linspace(0, tolerance, k + 1)[1:]
    out = [0.0]
    for a in side:
        out += [a, -a]
    return np.array(out)


def single_normal_poses(patch: Patch, n_angles: int) -> ScanPose:
    """The single-normal pose set: the nominal pose turned by :func:`rotation_samples` only."""
    turns = rotation_samples(float(patch.rot_tolerance), n_angles)
    H0 = np.asarray(patch.H_o_rw, float)
    H = np.array([H0 @ make_pose(Rotation.from_rotvec([0, 0, a])) for a in turns])
    return ScanPose(H, np.zeros(len(turns)), turns, np.zeros(len(turns)))


@dataclass
class _Batch:
    q: np.ndarray
    configs: np.ndarray
    count: np.ndarray
    reasons: np.ndarray


def _solve_all(robot, H, tool, seed_q):
    """Closed-form IK of every pose (all branches) for OPW arms; numerical IK (one solution per pose,
    seeded with the previous pose's solution) for other arms."""
    if getattr(robot, "opw", None) is not None:
        return robot.ik_batch(H, tool=tool, seed=seed_q)
    N = len(H)
    q = np.full((N, 1, robot.n), np.nan)
    cf = np.zeros((N, 1, 3), np.int8)
    count = np.zeros(N, int)
    reasons = np.full(N, "", dtype=object)
    seed = seed_q
    for i in range(N):
        r = robot.ik(H[i], tool=tool, seed=seed)
        if r.ok:
            q[i, 0] = r.solutions[0]
            if np.shape(r.configs)[-1:] == (3,):
                cf[i, 0] = r.configs[0]
            count[i] = 1
            seed = r.solutions[0]
        else:
            reasons[i] = (LossReason.OUT_OF_REACH if r.reason in ("out of reach", "no convergence")
                          else LossReason.JOINT_LIMIT).value
    return _Batch(q, cf, count, reasons)


def pose_score(robot: Robot, q: np.ndarray, cond: np.ndarray, tilt: np.ndarray, shift: np.ndarray, fov: float,
               fov_max: float) -> np.ndarray:
    """Score (k,) of candidates (see module docstring)."""
    lo, hi = np.asarray(robot.q_min, float), np.asarray(robot.q_max, float)
    margin = np.min(np.minimum(q - lo, hi - q) / (0.25 * (hi - lo)), axis=1)
    return (np.clip(margin, 0, 1) + np.clip(np.asarray(cond) / 0.1, 0, 1) + 0.5 * np.cos(tilt)
            + 0.25 * fov / fov_max - 0.25 * np.abs(shift) / 1e-3)


class CollisionCache:
    """Collision verdicts and colliding pairs by configuration (2 pi copies share geometry).

    approach : None, or (q, H_o_rw) -> None when the scan pose can be approached along the beam, else the
        :class:`Loss` (planner.motion.approach.beam_line): a patch's best candidate must pass it.
    """

    def __init__(self, world):
        self.world = world
        self.pairs: dict[bytes, tuple | None] = {}
        self.approach = None

    def pair(self, q: ArrayLike) -> tuple | None:
        """The first colliding pair at ``q``, None when free."""
        key = np.round(np.remainder(np.asarray(q) + np.pi, 2 * np.pi), 9).tobytes()
        if key not in self.pairs:
            hit = self.world.collisions(q, first_only=True)
            self.pairs[key] = tuple(hit[0]) if hit else None
        return self.pairs[key]


def _flatten(ik, poses: ScanPose):
    rows = np.repeat(np.arange(len(poses)), ik.count)
    q = np.concatenate([ik.q[r, :int(ik.count[r])] for r in range(len(poses))]) if rows.size else np.zeros((0, 6))
    cf = (np.concatenate([ik.configs[r, :int(ik.count[r])] for r in range(len(poses))]) if rows.size
          else np.zeros((0, 3), np.int8))
    return rows, q, cf


def _empty_loss(reasons, poses: ScanPose, robot, tool) -> Loss:
    if all(str(x) == LossReason.OUT_OF_REACH.value for x in reasons):
        gap = reach_gap(robot, tool, poses.H)
        return Loss(LossReason.OUT_OF_REACH, f"flange target {1000 * gap:.1f} mm beyond the arm's reach"
                    if gap > 0 else "no IK branch for any pose", distance=max(gap, 0.0))
    return joint_limit_loss(robot, tool, poses.H)


def joint_limit_loss(robot: Robot, tool: Tool, H_o_rw: np.ndarray) -> Loss:
    """The loss of poses ``H_o_rw`` (k, 4, 4) whose every IK branch leaves the joint limits: the joint of the
    branch closest to its limits (each joint at its 2 pi copy nearest its range), what it needs and its limit."""
    if getattr(robot, "opw", None) is None:
        return Loss(LossReason.JOINT_LIMIT, "numerical IK found no solution inside the joint limits")
    Q = robot.ik_branches(np.asarray(H_o_rw, float), tool=tool).reshape(-1, robot.n)
    Q = Q[np.all(np.isfinite(Q), axis=1)]
    if len(Q) == 0:
        return Loss(LossReason.JOINT_LIMIT, "no IK branch inside the joint limits")
    lo, hi = np.asarray(robot.q_min, float), np.asarray(robot.q_max, float)
    C = Q[:, :, None] + 2 * np.pi * np.arange(-2, 3)[None, None, :]
    over = np.maximum(np.maximum(lo[None, :, None] - C, C - hi[None, :, None]), 0.0)
    pick = np.argmin(over, axis=2)
    value = np.take_along_axis(C, pick[..., None], axis=2)[..., 0]
    excess = np.take_along_axis(over, pick[..., None], axis=2)[..., 0]
    row = int(np.argmin(excess.max(axis=1)))
    j = int(np.argmax(excess[row]))
    limit = hi[j] if value[row, j] > hi[j] else lo[j]
    return Loss(LossReason.JOINT_LIMIT, f"joint {j + 1} at its limit: needs {np.degrees(value[row, j]):.1f} deg, "
                f"limit {np.degrees(limit):.1f} deg (the closest of {len(Q)} IK branches)", joint=j + 1)


_REACH_SPHERES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def reach_sphere(robot: Robot) -> tuple[np.ndarray, float]:
    """(centre, radius): joint 2's origin at q = 0 and the largest flange distance from it over the
    joint 2 / joint 3 ranges (the arm's reach sphere; exact for arms whose axis 2 meets axis 1).
    Computed once per robot model (625 forward kinematics) and kept while the robot lives."""
    known = _REACH_SPHERES.get(robot)
    if known is None:
        known = _REACH_SPHERES[robot] = _reach_sphere_of(robot)
    return known


def _reach_sphere_of(robot: Robot) -> tuple[np.ndarray, float]:
    frame = "joint_2" if "joint_2" in robot.frame_names else robot.flange_frame
    centre = robot.fk(np.zeros(robot.n), frame)[:3, 3]
    g2, g3 = np.meshgrid(np.linspace(robot.q_min[1], robot.q_max[1], 25), np.linspace(robot.q_min[2], robot.q_max[2], 25))
    Q = np.zeros((g2.size, robot.n))
    Q[:, 1], Q[:, 2] = g2.ravel(), g3.ravel()
    radius = float(np.max(np.linalg.norm(robot.fk(Q, robot.flange_frame)[:, :3, 3] - centre, axis=1)))
    return centre, radius


def reach_gap(robot: Robot, tool: Tool, H_o_rw: np.ndarray) -> float:
    """Smallest distance (m) by which the flange targets of ``H_o_rw`` (k, 4, 4) lie outside the arm's
    reach sphere (<= 0: inside it, so the pose fails for its orientation, not its distance)."""
    centre, radius = reach_sphere(robot)
    H_g = np.asarray(H_o_rw, float) @ np.linalg.inv(np.asarray(tool.H_og, float))
    d = np.linalg.norm(H_g[:, :3, 3] - centre, axis=1) - radius
    return float(d.min()) if len(d) else 0.0


def solve_pose_set(poses: ScanPose, fov: float, fov_max: float, robot: Robot, tool: Tool, cache: CollisionCache,
                   singular_threshold: float, keep: int = DEFAULT_KEEP, seed_q: ArrayLike | None = None) -> Candidates:
    """The ``keep`` best collision-free candidates of one patch's pose set (see module docstring)."""
    counts = {"poses": len(poses)}
    none = (np.zeros((0, 6)), np.zeros((0, 3), np.int8), np.zeros(0), np.zeros((0, 4, 4)), np.zeros(0))
    if len(poses) == 0:
        return Candidates(*none, Loss(LossReason.DEPTH_WINDOW), counts, fov)
    ik = _solve_all(robot, poses.H, tool, seed_q)
    rows, q, cf = _flatten(ik, poses)
    counts["ik"] = len(q)
    if len(q) == 0:
        return Candidates(*none, _empty_loss(ik.reasons, poses, robot, tool), counts, fov)
    cond = inverse_conditions(robot, q)
    ok = np.flatnonzero(cond >= singular_threshold)
    counts["not_singular"] = int(ok.size)
    if ok.size == 0:
        return Candidates(*none, Loss(LossReason.SINGULAR, "every IK solution is near a singularity"), counts, fov)
    score = pose_score(robot, q[ok], cond[ok], poses.tilt[rows[ok]], poses.shift[rows[ok]], fov, fov_max)
    free: list[int] = []
    pairs: dict[tuple, int] = {}
    blocked: Loss | None = None  # the first approach along the beam that failed
    for k in ok[np.argsort(-score, kind="stable")]:
        hit = cache.pair(q[k])
        if hit is not None:
            pairs[hit] = pairs.get(hit, 0) + 1
            continue
        if not free and getattr(cache, "approach", None) is not None:
            why = cache.approach(q[k], poses.H[rows[k]])
            if why is not None:
                blocked = blocked or why
                continue
        free.append(k)
        if len(free) >= keep:
            break
    counts["collision_free"] = len(free)
    if not free and blocked is not None:
        return Candidates(*none, blocked, counts, fov)
    if not free:
        pair = max(pairs, key=lambda p: pairs[p])
        return Candidates(*none, Loss(LossReason.COLLISION, f"{pair[0]} vs {pair[1]} in {pairs[pair]} of "
                                      f"{ok.size} solutions", pair=pair), counts, fov)
    f = np.array(free)
    r = rows[f]
    sc = pose_score(robot, q[f], cond[f], poses.tilt[r], poses.shift[r], fov, fov_max)
    return Candidates(q[f], cf[f], poses.turn[r], poses.H[r], cond[f], None, counts, fov, poses.tilt[r].copy(),
                      poses.shift[r].copy(), sc)


def patch_candidates(patches: Sequence[Patch], robot: Robot, tool: Tool, world: CollisionWorld, n_angles: int = DEFAULT_N_ANGLES,
                     singular_threshold: float = DEFAULT_SINGULAR_THRESHOLD, seed_q: ArrayLike | None = None,
                     keep: int | None = None) -> list[Candidates]:
    """Candidates of every patch over its single-normal pose set (turns within its rotation tolerance);
    ``keep`` None keeps every collision-free solution."""
    if not (np.isfinite(singular_threshold) and 0 <= singular_threshold < 1):
        raise bad_input(PlanInputError, "singular_threshold", singular_threshold,
                        "an inverse condition number threshold lies in [0, 1)")
    cache = CollisionCache(world)
    fov_max = max([float(getattr(p, "fov", 0.010)) for p in patches], default=0.010)
    return [solve_pose_set(single_normal_poses(p, n_angles), float(getattr(p, "fov", 0.010)), fov_max, robot, tool,
                           cache, singular_threshold, keep if keep is not None else 10 ** 9, seed_q)
            for p in patches]

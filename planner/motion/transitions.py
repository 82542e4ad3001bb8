"""Collision-free joint-space transitions between consecutive scan poses.

1. **Straight**: the joint-space segment is used when :meth:`CollisionWorld.segment_free` certifies it
   (no robot or tool point moves more than ``world.resolution`` (2 mm) between two checked
   configurations, each checked with margins inflated by that amount, so the margins hold continuously).
2. **OMPL**: otherwise RRTConnect in joint space (bounds = joint limits) with the FCL validity checker;
   OMPL checks motions every ``ompl_resolution`` rad (default 0.5 deg; it is set as a fraction of the
   space's extent), with edges of at most ``ompl_range`` (0.5 rad). The solution is simplified with
   OMPL's fixed-effort ``PathSimplifier.simplifyMax`` (shortcutting + vertex reduction + smoothing), and
   then every edge is certified again with ``segment_free``; an edge that fails is replaced by a fresh
   OMPL path between its ends at a 4x finer motion resolution (``repairs`` times at most), else the
   transition fails.

Determinism: the same query gives the same path, in any process and after any other query.

* Each OMPL query seeds OMPL's seed generator with :func:`query_seed` (a hash of the two configurations,
  the motion resolution and the plan seed) before any OMPL object is made; every random number generator of
  the query (planner, state sampler, nearest-neighbour structure, simplifier) is created after it.
* The query is made between the two configurations rounded to OMPL_QUANTUM (0.01 rad, when the rounded
  ones are valid; :func:`_snapped`), so configurations that differ by noise far below it (IK on a mesh
  moved by nanometres) give the same path, not merely the same seed.
* Planning stops after a fixed amount of work, ``max_checks`` state validity checks (an OMPL
  PlannerTerminationCondition counting them), never after a wall-clock time. ``time_cap`` (s) is only a
  safety limit: a query that reaches it before its work budget fails with a reason saying so, so a slow
  machine gives a failed transition with that reason, never a different path.

A failed transition is returned with ``ok=False`` and a reason, never as a path.
"""
from __future__ import annotations

import gc
import hashlib
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PlanInputError, bad_input

if TYPE_CHECKING:
    from planner.motion.collision import CollisionWorld
    from robots.typing import ArrayLike

DEFAULT_OMPL_RESOLUTION = np.deg2rad(0.5)
#: RRTConnect's maximum edge length (rad): short edges keep each motion check cheap
DEFAULT_OMPL_RANGE = 0.5
#: state validity checks one OMPL query may spend (its work budget)
DEFAULT_MAX_CHECKS = 10000
#: wall-clock safety cap (s) of one OMPL query; reaching it fails the transition
DEFAULT_TIME_CAP = 30.0


@dataclass
class Transition:
    """A joint-space path between two scan configurations.

    waypoints : (k, 6) rad, first = start, last = goal (k = 2 for a straight segment).
    method : "straight" or "ompl". ok : False when no certified path was found (reason says why).
    planning_time : wall time spent (s).
    """

    waypoints: np.ndarray
    method: str
    ok: bool
    planning_time: float
    reason: str = ""
    stats: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"method": self.method, "ok": bool(self.ok), "planning_time_s": float(self.planning_time),
                "n_waypoints": int(len(self.waypoints)), "reason": self.reason, **self.stats}


@dataclass
class TransitionRecord:
    """One transition the planner tried between two patches, as the plan keeps it.

    from_id, to_id : patch ids. method : "straight" | "ompl". ok : a certified path was found.
    planning_time : s. n_waypoints : path vertices. reason : why not, when not ok.
    used : the path is part of the final trajectory; duration : its timed duration (s) when used;
    slowdown : timing's rescale factor; corner_stops : timed with a stop at every OMPL corner.
    stats : other figures (e.g. OMPL repairs).
    """

    from_id: int
    to_id: int
    method: str
    ok: bool
    planning_time: float
    n_waypoints: int
    reason: str = ""
    used: bool = False
    duration: float | None = None
    slowdown: float | None = None
    corner_stops: bool = False
    stats: dict = field(default_factory=dict)

    @classmethod
    def of(cls, from_id: int, to_id: int, tr: Transition) -> TransitionRecord:
        return cls(int(from_id), int(to_id), tr.method, bool(tr.ok), float(tr.planning_time), len(tr.waypoints),
                   tr.reason, stats=dict(tr.stats))

    def to_dict(self) -> dict:
        return {"from": self.from_id, "to": self.to_id, "method": self.method, "ok": self.ok,
                "planning_time_s": self.planning_time, "n_waypoints": self.n_waypoints, "reason": self.reason,
                "used": self.used, "duration_s": self.duration, "slowdown": self.slowdown,
                "corner_stops": self.corner_stops, **self.stats}

    @classmethod
    def from_dict(cls, d: dict) -> TransitionRecord:
        known = {"from", "to", "method", "ok", "planning_time_s", "n_waypoints", "reason", "used", "duration_s",
                 "slowdown", "corner_stops"}
        return cls(int(d["from"]), int(d["to"]), str(d["method"]), bool(d["ok"]), float(d.get("planning_time_s", 0.0)),
                   int(d.get("n_waypoints", 2)), str(d.get("reason", "")), bool(d.get("used", False)),
                   None if d.get("duration_s") is None else float(d["duration_s"]),
                   None if d.get("slowdown") is None else float(d["slowdown"]), bool(d.get("corner_stops", False)),
                   {k: v for k, v in d.items() if k not in known})


def _quiet_ompl():
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_ERROR)


#: joint values are hashed in these steps (rad), so that noise far below them (IK on a mesh moved by a few
#: nanometres) gives the same seed
SEED_QUANTUM = 1e-6
#: OMPL plans between the two configurations rounded to this step (rad); see :func:`_snapped`
OMPL_QUANTUM = 0.01


def query_seed(qa: ArrayLike, qb: ArrayLike, resolution: float, seed: int) -> int:
    """The OMPL seed of one query: a hash of its two configurations (rad, in steps of SEED_QUANTUM), motion
    resolution and the plan seed, in [1, 2**31 - 1] (OMPL refuses 0)."""
    h = hashlib.blake2b(digest_size=8)
    q = np.rint(np.concatenate([np.ravel(qa), np.ravel(qb)]) / SEED_QUANTUM).astype(np.int64)
    for x in (q, np.float64(resolution), np.int64(seed)):
        h.update(np.ascontiguousarray(x).tobytes())
    return 1 + int.from_bytes(h.digest(), "little") % (2 ** 31 - 2)


def _seed_ompl(seed: int) -> None:
    """Reset OMPL's seed generator: every RNG made after this draws a seed that depends on ``seed`` only.

    OMPL logs an error when its generator has been used before (RNGs made earlier keep their seeds); no
    RNG of an earlier query is used by the next one, so that message does not apply here and is muted."""
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed))
    _quiet_ompl()


@dataclass
class _Budget:
    """Work budget of one OMPL query: state validity checks, with a wall-clock safety cap (s)."""

    max_checks: int
    time_cap: float
    checks: int = 0
    capped: bool = False
    t0: float = field(default_factory=time.perf_counter)

    def done(self) -> bool:
        if self.checks >= self.max_checks:
            return True
        if time.perf_counter() - self.t0 > self.time_cap:
            self.capped = True
        return self.capped


def _space(world):
    from ompl import base as ob

    lo, hi = np.asarray(world.robot.q_min, float), np.asarray(world.robot.q_max, float)
    space = ob.RealVectorStateSpace(6)
    b = ob.RealVectorBounds(6)
    for i in range(6):
        b.setLow(i, float(lo[i]))
        b.setHigh(i, float(hi[i]))
    space.setBounds(b)
    return space, float(np.linalg.norm(hi - lo))


def _ompl_path(world, qa, qb, budget: _Budget, resolution, seed, step):
    """One OMPL RRTConnect query within ``budget``; returns (waypoints or None, status string)."""
    from ompl import base as ob
    from ompl import geometric as og

    _seed_ompl(query_seed(qa, qb, resolution, seed))
    space, extent = _space(world)
    ss = og.SimpleSetup(space)
    buf = np.zeros(6)

    def valid(s):
        budget.checks += 1
        for i in range(6):
            buf[i] = s[i]
        return bool(world.is_valid(buf))

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(float(resolution / extent))
    st, gl = space.allocState(), space.allocState()
    for i in range(6):
        st[i] = float(qa[i])
        gl[i] = float(qb[i])
    ss.setStartAndGoalStates(st, gl)
    planner = og.RRTConnect(si)
    planner.setRange(float(step))
    ss.setPlanner(planner)
    status = ss.solve(ob.PlannerTerminationCondition(budget.done))
    out = None
    text = str(status)
    if ss.haveExactSolutionPath() and not budget.capped:
        path = ss.getSolutionPath()
        # fixed-effort simplification (deterministic for a seeded RNG, unlike the time-limited one)
        simplifier = og.PathSimplifier(si)
        simplifier.simplifyMax(path)
        del simplifier
        out = np.array([[path.getState(k)[j] for j in range(6)] for k in range(path.getStateCount())])
    del ss, si, space, st, gl, planner
    gc.collect()
    return out, text


def _snapped(world, q: np.ndarray) -> np.ndarray:
    """``q`` rounded to OMPL_QUANTUM when that configuration is valid too, else ``q`` itself.

    RRTConnect and its shortcutting are chaotic in their inputs: start and goal moved by a few microradians
    (IK on a mesh moved by nanometres) give another path, with the same seed, and another cycle time. The
    query is made on rounded ends, so such inputs give the same query, seed and path; the exact ends then
    replace the rounded ones and every edge is certified (or repaired) as always. An input within its
    noise of a rounding boundary can still flip (for 3 urad of noise about one query in a hundred)."""
    r = np.round(q / OMPL_QUANTUM) * OMPL_QUANTUM
    return r if world.is_valid(r) else q


def _no_path(budget: _Budget, status: str) -> str:
    if budget.capped:
        return (f"OMPL stopped at its wall-clock safety cap of {budget.time_cap:.3g} s after {budget.checks} of "
                f"its {budget.max_checks} state checks (a path found later would depend on the machine's speed); "
                "raise limits.transition_time_limit")
    return f"OMPL RRTConnect found no path within {budget.max_checks} state checks ({status})"


def _check_budget(max_checks, time_cap, ompl_resolution) -> None:
    if isinstance(max_checks, bool) or not (isinstance(max_checks, (int, np.integer)) and max_checks > 0):
        raise bad_input(PlanInputError, "max_checks", max_checks,
                        "an OMPL work budget is a whole number of state checks > 0, e.g. 10000")
    if not (np.isfinite(time_cap) and time_cap > 0):
        raise bad_input(PlanInputError, "time_cap", time_cap, "an OMPL wall-clock safety cap is > 0 s, e.g. 30")
    if not (np.isfinite(ompl_resolution) and 0 < ompl_resolution < 0.5):
        raise bad_input(PlanInputError, "ompl_resolution", ompl_resolution,
                        "a motion-check step in (0, 0.5) rad, e.g. 0.0087 (0.5 deg)")


def plan_transition(world: CollisionWorld, qa: ArrayLike, qb: ArrayLike, max_checks: int = DEFAULT_MAX_CHECKS, time_cap: float = DEFAULT_TIME_CAP,
                    ompl_resolution: float = DEFAULT_OMPL_RESOLUTION, repairs: int = 3, seed: int = 0,
                    ompl_range: float = DEFAULT_OMPL_RANGE) -> Transition:
    """Certified joint-space path ``qa -> qb`` (rad): straight if possible, else OMPL (see module docstring).

    max_checks : OMPL state validity checks per query; time_cap : wall-clock safety cap per query (s).
    """
    _check_budget(max_checks, time_cap, ompl_resolution)
    qa = np.asarray(qa, float)
    qb = np.asarray(qb, float)
    t0 = time.perf_counter()
    bad = world.configs_free(np.array([qa, qb]))  # both ends in one batched check
    if bad >= 0:
        return Transition(np.array([qa, qb]), "straight", False, time.perf_counter() - t0,
                          f"the {('start', 'goal')[bad]} configuration is in collision or outside the joint limits")
    ok, _ = world.segment_free(qa, qb)
    if ok:
        return Transition(np.array([qa, qb]), "straight", True, time.perf_counter() - t0)
    budget = _Budget(int(max_checks), float(time_cap))
    way, status = _ompl_path(world, _snapped(world, qa), _snapped(world, qb), budget, ompl_resolution, seed, ompl_range)
    if way is None:
        return Transition(np.array([qa, qb]), "ompl", False, time.perf_counter() - t0,
                          _no_path(budget, status))
    way[0], way[-1] = qa, qb
    n_repairs, k, checks = 0, 0, budget.checks
    while k < len(way) - 1:
        ok, _ = world.segment_free(way[k], way[k + 1])
        if ok:
            k += 1
            continue
        if n_repairs >= repairs:
            return Transition(way, "ompl", False, time.perf_counter() - t0,
                              f"edge {k} of the OMPL path failed certification after {repairs} repairs")
        n_repairs += 1
        budget = _Budget(int(max_checks), float(time_cap))
        sub, status = _ompl_path(world, way[k], way[k + 1], budget, ompl_resolution / 4, seed, ompl_range)
        checks += budget.checks
        if sub is None:
            return Transition(way, "ompl", False, time.perf_counter() - t0,
                              f"edge {k} of the OMPL path failed certification and could not be re-planned: "
                              + _no_path(budget, status))
        way = np.vstack([way[:k], sub, way[k + 2:]])
    return Transition(way, "ompl", True, time.perf_counter() - t0, stats={"repairs": n_repairs, "ompl_checks": checks})

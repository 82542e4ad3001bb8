"""The FCL collision world: robot links, the tool, the scanned object, the table and cell obstacles.

Safety rule (what "collision-free" means here)
------------------------------------------------
* **Object (tissue)**: every robot and tool shape stays at least ``margin`` (default 5 mm) away from
  the object mesh, everywhere, scan poses included. At a scan pose the scan-head envelope sits
  ~18.8 mm above the tissue (the lens envelope ends 18 mm above the depth window, whose top is
  0.8 mm above the surface), so the default margin never excludes a head-on scan pose.
* **Cell**: robot and tool shapes stay ``cell_margin`` (default 2 mm) away from the table and obstacles
  (primitive obstacles are inflated by it; against mesh obstacles the moving shapes are).
* **Self**: robot link shapes and tool shapes do not intersect, except adjacent links, robot links two
  apart on the chain (their envelopes overlap around the link between; the joint limits keep the real
  parts apart) and pairs that touch in every sampled configuration (listed in ``excluded_pairs``).
  The tool is checked against every robot link but the last.
* **Misplaced bodies are refused, never dropped**: an obstacle, the table or the object mesh that
  intersects a robot link in every sampled configuration, an obstacle or object that intersects the
  robot's fixed base, and an object mesh reaching below the table top raise PlanInputError naming it.

Checks use primitives inflated by the margin (a box grows by 2 m per side, a cylinder by m in radius
and 2 m in length: a superset of the true offset shape, so conservative) and FCL's boolean
``collide``, which is ~3 us per pair against ~1.7 ms for a mesh distance query.

Continuous motion
-----------------
:meth:`CollisionWorld.segment_free` certifies a straight joint-space segment: every moving shape is
further inflated by ``resolution`` (default 2 mm) and configurations are checked so that between two
checks no point of the robot or tool moves more than ``resolution``; the bound per step is
``1.05 * sum_j r_j |dq_j|`` with ``r_j`` the largest distance from joint j's axis to any point of a
shape downstream of it (+ 2 * resolution; see ``SWEEP_SAFETY``). So a segment that passes keeps the margins continuously, not just at samples.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import fcl
import numpy as np

from robots.tool import Shape
from robots.typing import ArrayLike

from ..errors import PlanInputError, bad_input
from .cover import SurfaceCover, surface_cover
from .distance_cells import DistanceCells
from .kinematics import frame_poses, joint_tables
from .obb import axis_reach, half_extents, pairs_close, point_distance, static_close

if TYPE_CHECKING:
    import trimesh

    from robots.robot import Robot
    from robots.typing import ArrayLike

DEFAULT_MARGIN = 0.005
DEFAULT_CELL_MARGIN = 0.002
DEFAULT_RESOLUTION = 0.002
#: safety factor on the swept-distance bound. Within one certified step every point moves at most
#: ``resolution`` and every joint turns by well under 0.01 rad, so r_j changes by at most
#: 2 * resolution + 0.01 r_j; 1.05 plus the 2 * resolution added in ``reach_radii`` covers it.
SWEEP_SAFETY = 1.05
#: certify_path refines until one sample step moves at most FINE x resolution
FINE = 0.1


def _geometry(shape: Shape, inflate: float):
    d = shape.dims
    if shape.kind == "box":
        return fcl.Box(d[0] + 2 * inflate, d[1] + 2 * inflate, d[2] + 2 * inflate)
    if shape.kind == "cylinder":
        return fcl.Cylinder(d[0] + inflate, d[1] + 2 * inflate)
    return fcl.Sphere(d[0] + inflate)


def _bounding_radius(shape: Shape) -> float:
    d = shape.dims
    if shape.kind == "box":
        return 0.5 * float(np.linalg.norm(d))
    if shape.kind == "cylinder":
        return float(np.hypot(d[0], d[1] / 2))
    return float(d[0])


def _inflated_radius(shape: Shape, inflate: float) -> float:
    """Bounding radius (m) of ``shape`` inflated as :func:`_geometry` does (a box grows on every face, so its
    corners move by sqrt(3) * inflate)."""
    d = np.asarray(shape.dims, float)
    if shape.kind == "box":
        return 0.5 * float(np.linalg.norm(d + 2 * inflate))
    if shape.kind == "cylinder":
        return float(np.hypot(d[0] + inflate, d[1] / 2 + inflate))
    return float(d[0] + inflate)


def inscribed_balls(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Balls inside ``shape`` (centres (m, 3) in the shape's frame, radii (m,), m): a row along its longest
    axis (a box's or a cylinder's; a sphere is its own ball), each as large as the shape allows there."""
    d = np.asarray(shape.dims, float)
    if shape.kind == "sphere":
        return np.zeros((1, 3)), d[:1].copy()
    if shape.kind == "cylinder":
        half, axis, side = d[1] / 2, 2, d[0]
    else:
        axis = int(np.argmax(d))
        half, side = d[axis] / 2, float(np.min(np.delete(d, axis)) / 2)
    t = np.linspace(-half, half, int(np.ceil(2 * half / max(side, 1e-6))) * 2 + 1)
    c = np.zeros((len(t), 3))
    c[:, axis] = t
    return c, np.minimum(side, half - np.abs(t))


def _transform(H) -> fcl.Transform:
    return fcl.Transform(H[:3, :3], H[:3, 3])


def mesh_bvh(vertices: ArrayLike, faces: ArrayLike) -> fcl.BVHModel:
    """FCL BVH model of a triangle mesh (vertices in metres)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise bad_input(PlanInputError, "object mesh", (v.shape, f.shape), "need (n,3) vertices and (m,3) faces")
    m = fcl.BVHModel()
    m.beginModel(len(v), len(f))
    m.addSubModel(v, f)
    m.endModel()
    return m


#: An object clearance query builds a BVH of the candidate triangles only when they are fewer than this fraction
#: of the mesh (the closest point is on one of them: the whole mesh's BVH gives the same distance)
COMPACT_FRACTION = 0.05


#: Spacing (m) of the points covering the object surface: the clearance and near-tissue bounds are loose by up to
#: this; COVER_POINTS: about how many points a large coarse mesh may get (its spacing grows instead)
COVER_SPACING = 0.002
COVER_POINTS = 400_000
#: Leaf size of the covering points' k-d tree: the queries come from points along paths near a surface, for which
#: 64 answers the near tests of the 60 deg sphere-cap plan 1.17x faster than scipy's default 16 (replayed call by
#: call, ``benchmarks/plan.py --cap60``)
COVER_LEAF = 64

#: How far (m) the object mesh may reach below the table top (meshing noise) before it is refused.
TABLE_TOLERANCE = 0.001


def check_above_table(mesh: trimesh.Trimesh, table_z: float | None) -> None:
    """Refuse an object mesh that reaches below the table top (by more than TABLE_TOLERANCE), with the numbers."""
    if table_z is None:
        return
    z = np.asarray(mesh.vertices, float)[:, 2]
    below = z < table_z - TABLE_TOLERANCE
    if below.any():
        raise bad_input(PlanInputError, "object mesh", f"lowest point z = {1000 * z.min():.1f} mm, "
                        f"{100 * below.mean():.1f} % of the vertices below the table top at z = {1000 * table_z:.1f} mm",
                        "the object stands on the table: check the mesh's frame and units (RW, metres) and the "
                        "cell's table.top_z_m, or place the mesh on the table")


def base_overlaps(robot: Robot, bodies: Any) -> dict:
    """{body name: [names of the robot's fixed base shapes it intersects]} for (name, fcl.CollisionObject) bodies."""
    model = robot.model
    out: dict[str, list[str]] = {}
    req = fcl.CollisionRequest()
    for link, shapes in robot.collision_shapes.items():
        fid = model.getFrameId(link)
        if int(model.frames[fid].parentJoint) != 0:
            continue  # moved by a joint: not part of the fixed base
        for shape in shapes:
            H = np.asarray(model.frames[fid].placement.homogeneous) @ shape.H_shape_parent
            base = fcl.CollisionObject(_geometry(shape, 0.0), _transform(H))
            for name, body in bodies:
                if fcl.collide(base, body, req, fcl.CollisionResult()) > 0:
                    out.setdefault(name, []).append(shape.name if link in shape.name else f"{link}/{shape.name}")
    return out


def check_object_placement(robot: Robot, mesh: trimesh.Trimesh, table_z: float | None) -> fcl.CollisionObject:
    """Refuse an object mesh below the table top or through the robot's base, before any planning (PlanInputError
    with the numbers). Returns the mesh's FCL body (for ``CollisionWorld(object_body=)``)."""
    check_above_table(mesh, table_z)
    obj = fcl.CollisionObject(mesh_bvh(mesh.vertices, mesh.faces), fcl.Transform())
    _refuse_overlaps({}, base_overlaps(robot, [("the object mesh", obj)]), 0)
    return obj


def _refuse_overlaps(touching: dict, base: dict, n_configs: int) -> None:
    """Raise naming every cell body that intersects the robot's base or its links in every configuration tried."""
    if not touching and not base:
        return
    parts = [f"{name} intersects the robot's base ({', '.join(shapes)})" for name, shapes in base.items()]
    parts += [f"{name} intersects {', '.join(links)} in all {n_configs} configurations tried"
              for name, links in touching.items() if name not in base]
    raise bad_input(PlanInputError, "cell", "; ".join(parts),
                    "it is placed through the robot: move or resize it (cell file xyz_m / dims_m, or the object "
                    "mesh's pose); it is never left out of the collision checks")


@dataclass
class _Moving:
    name: str
    link: str          # frame the shape is attached to
    shape: Shape
    joint: int         # index of the last joint moving it (0-based), -1 for the base
    swept: fcl.CollisionObject      # inflated by resolution (+ cell margin handled on static side)
    near_object: fcl.CollisionObject  # inflated by margin + resolution
    near_cell: fcl.CollisionObject    # inflated by cell margin + resolution (against mesh obstacles)
    nominal: fcl.CollisionObject    # true size, for distance reports
    radius: float


@dataclass
class _CellBodies:
    """The static bodies of the cell: table, primitive obstacles and mesh obstacles."""

    static: list[tuple[str, fcl.CollisionObject, fcl.CollisionObject]]  # name, cell margin applied, nominal
    bounds: list[tuple]   # per body ("table", top z incl. margin) | ("sphere", centre, radius incl. margin)
    mesh_indices: list[int]  # indices into ``static`` of the mesh obstacles


@dataclass
class _ObjectIndex:
    """The object mesh as an FCL body and its broad phase (bounding sphere, k-d tree of covering points).

    Every point of the surface lies within ``cover.radius`` of one of ``cover.points`` on the same face
    (:mod:`planner.motion.cover`), so the distance to the surface is at least (distance to the nearest point) -
    ``cover.radius``.
    """

    body: fcl.CollisionObject
    centre: np.ndarray       # (3,) centre of the bounding box (m)
    radius: float            # half the bounding-box diagonal (m)
    tree: Any                # scipy cKDTree of the points
    cells: DistanceCells     # threshold tests on the distance to the points (the near tests)
    cover: SurfaceCover      # the covering points (m) and the faces each lies on
    vertices: np.ndarray     # (n, 3) float, the mesh's
    faces: np.ndarray        # (m, 3) int64, the mesh's


def _check_clearances(margin: float, cell_margin: float, resolution: float) -> None:
    """Refuse a clearance that is not a finite distance >= 0 m, or a resolution that is not > 0 m."""
    for name, v in (("margin", margin), ("cell_margin", cell_margin), ("resolution", resolution)):
        if not (np.isfinite(v) and v >= 0):
            raise bad_input(PlanInputError, name, v, "a clearance must be a finite distance >= 0 in metres")
    if resolution <= 0:
        raise bad_input(PlanInputError, "resolution", resolution, "the motion-check resolution must be > 0 m")


def _cell_bodies(table_z: float | None, obstacles, obstacle_meshes, cell_margin: float) -> _CellBodies:
    """FCL bodies of the table (a 4 m x 4 m x 1 m box under ``table_z``), the primitive obstacles (inflated by
    ``cell_margin``) and the mesh obstacles, with the bounds of each for the broad phase."""
    cell = _CellBodies([], [], [])
    if table_z is not None:
        big = 4.0
        H = np.eye(4)
        H[2, 3] = table_z - 0.5 + cell_margin
        H0 = H.copy()
        H0[2, 3] = table_z - 0.5
        cell.static.append(("table", fcl.CollisionObject(fcl.Box(big, big, 1.0), _transform(H)),
                            fcl.CollisionObject(fcl.Box(big, big, 1.0), _transform(H0))))
        cell.bounds.append(("table", table_z + cell_margin))
    for s in obstacles:
        cell.static.append((f"obstacle/{s.name}", fcl.CollisionObject(_geometry(s, cell_margin),
                                                                        _transform(s.H_shape_parent)),
                            fcl.CollisionObject(_geometry(s, 0.0), _transform(s.H_shape_parent))))
        cell.bounds.append(("sphere", np.asarray(s.H_shape_parent, float)[:3, 3],
                            _bounding_radius(s) + 2 * cell_margin))
    for name, om in obstacle_meshes:
        o = fcl.CollisionObject(mesh_bvh(om.vertices, om.faces), fcl.Transform())
        cell.static.append((f"obstacle/{name}", o, o))
        lo, hi = np.asarray(om.bounds, float)
        cell.bounds.append(("sphere", 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)) + cell_margin))
        cell.mesh_indices.append(len(cell.static) - 1)
    return cell


def _object_index(mesh, table_z: float | None, body: fcl.CollisionObject | None = None) -> _ObjectIndex:
    """The object mesh (refused when it reaches below the table top) as an FCL body (``body`` if given: the
    mesh's own, e.g. from :func:`check_object_placement`) with its broad phase: points that cover the surface to
    :data:`COVER_SPACING` (coarser for a large coarse mesh, :data:`COVER_POINTS`)."""
    from scipy.spatial import cKDTree

    check_above_table(mesh, table_z)
    lo, hi = np.asarray(mesh.bounds, float)
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    if body is None:
        body = fcl.CollisionObject(mesh_bvh(v, f), fcl.Transform())
    spacing = max(COVER_SPACING, float(np.sqrt(4.0 * float(mesh.area) / COVER_POINTS)))
    cov = surface_cover(v, f, spacing)
    tree = cKDTree(cov.points, leafsize=COVER_LEAF)
    return _ObjectIndex(body, 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)), tree, DistanceCells(tree), cov, v, f)


class CollisionWorld:
    """Collision and clearance queries for a robot carrying a tool in a cell.

    Parameters
    ----------
    robot : robots.Robot (Pinocchio ``model`` with revolute joints, ``collision_shapes``, ``adjacent_pairs``,
        ``q_min``, ``q_max``).
    tool : robots.Tool (``shapes`` in the flange frame G) or None.
    object_mesh : trimesh.Trimesh in RW (m) or None.
    table_z : height (m) of the table top in RW, or None for no table.
    obstacles : robots.Shape in RW. obstacle_meshes : (name, trimesh.Trimesh in RW) pairs.
    margin, cell_margin, resolution : metres, see the module docstring.
    flange : name of the frame the tool is mounted on.
    seed : seed of the sampling that finds always-touching pairs.
    object_body : the FCL body of ``object_mesh`` if already built (:func:`check_object_placement` returns it).
    """

    def __init__(self, robot, tool=None, object_mesh=None, table_z=None, obstacles=(), margin=DEFAULT_MARGIN,
                 cell_margin=DEFAULT_CELL_MARGIN, resolution=DEFAULT_RESOLUTION, flange="flange", seed=0,
                 obstacle_meshes=(), object_body=None):
        _check_clearances(margin, cell_margin, resolution)
        self.robot = robot
        self.margin = float(margin)
        self.cell_margin = float(cell_margin)
        self.resolution = float(resolution)
        self.flange = flange
        self._req = fcl.CollisionRequest()
        self._dreq = fcl.DistanceRequest()

        import pinocchio as pin

        self._pin = pin
        self._model = robot.model
        self._data = robot.model.createData()
        self._adj = {frozenset(p) for p in getattr(robot, "adjacent_pairs", ())}
        self._last_link = list(robot.collision_shapes.keys())[-1]
        self._chain = self._joint_links()
        self.moving, self.base_shapes = self._moving_shapes(tool)
        self._fids = {ln: self._model.getFrameId(ln) for ln in {m.link for m in self.moving}}
        self._joints = joint_tables(self._model, self._fids)

        cell = _cell_bodies(table_z, obstacles, obstacle_meshes, self.cell_margin)
        self.static = cell.static
        self._static_mesh = cell.mesh_indices
        self._obj = _object_index(object_mesh, table_z, object_body) if object_mesh is not None else None
        self.object = self._obj.body if self._obj is not None else None

        self._shape_tables()
        self.excluded_pairs: list[tuple[str, str, str]] = []
        self._pairs_self, self._pairs_static = self._build_pairs(seed)
        self._pair_bounds(cell.bounds)

    # ------------------------------------------------------------------ construction
    def _joint_links(self):
        """Map frame name -> index (0-based) of the joint that moves it (-1: fixed to the base), from Pinocchio."""
        m = self.robot.model
        return {f.name: int(f.parentJoint) - 1 for f in m.frames}

    def _joint_of(self, link):
        return self._chain.get(link, -1)

    def _moving_shapes(self, tool) -> tuple[list[_Moving], list[tuple[str, Shape]]]:
        """The shapes moved by a joint (robot links, then the tool on the flange) and the (link, shape) pairs of
        the robot's fixed base."""
        moving: list[_Moving] = []
        base: list[tuple[str, Shape]] = []
        for link, shapes in self.robot.collision_shapes.items():
            for s in shapes:
                j = self._joint_of(link)
                if j < 0:
                    base.append((link, s))
                    continue
                moving.append(self._make_moving(s.name if link in s.name else f"{link}/{s.name}", link, s, j))
        if tool is not None:
            for s in tool.shapes:
                moving.append(self._make_moving(f"tool/{s.name}", self.flange, s, self._joint_of(self.flange)))
        return moving, base

    def _shape_tables(self) -> None:
        """Per-shape arrays of the placement step and the broad phase: the link each shape hangs on, its
        placement there, its bounding radius and which joints move it."""
        self._H = np.zeros((len(self.moving), 4, 4))
        self._link_order = sorted(self._fids)
        self._shape_link = np.array([self._link_order.index(mv.link) for mv in self.moving], int)
        self._H_shape = np.array([np.asarray(mv.shape.H_shape_parent, float) for mv in self.moving])
        # each shape's pose in the frame of the joint moving it (-1: the base), for the batched kinematics
        self._shape_joint = np.array([self._joints.frame_joint[mv.link][0] for mv in self.moving], int)
        self._shape_in_joint = np.array([self._joints.frame_joint[mv.link][1] @ self._H_shape[k]
                                         for k, mv in enumerate(self.moving)])
        self._centres = self._H[:, :3, 3]
        self._radii = np.array([m.radius for m in self.moving])
        # the bounding radius of each shape as the object check inflates it (margin + resolution)
        self._radii_near = np.array([_inflated_radius(m.shape, self.margin + self.resolution) for m in self.moving])
        self._half_swept = np.array([half_extents(m.shape, self.resolution) for m in self.moving]).reshape(-1, 3)
        self._moved_by = np.array([[j <= m.joint for j in range(len(self._joints.axes))] for m in self.moving])

    def _pair_bounds(self, bounds: list[tuple]) -> None:
        """Index arrays of the checked pairs and the bounds of their static bodies, for the vectorised broad phase."""
        self._pp_i = np.array([i for i, _ in self._pairs_self], int)
        self._pp_k = np.array([k for _, k in self._pairs_self], int)
        self._ps_i = np.array([i for i, _ in self._pairs_static], int)
        st = [bounds[s_] for _, s_ in self._pairs_static]
        self._ps_table = np.array([b[0] == "table" for b in st], bool)
        self._st_z = np.array([b[1] if b[0] == "table" else 0.0 for b in st])
        self._st_c = np.array([b[1] if b[0] == "sphere" else np.zeros(3) for b in st]).reshape(-1, 3)
        self._st_r = np.array([b[2] if b[0] == "sphere" else 0.0 for b in st])

    def _make_moving(self, name, link, s, j):
        return _Moving(name, link, s, j,
                       fcl.CollisionObject(_geometry(s, self.resolution)),
                       fcl.CollisionObject(_geometry(s, self.margin + self.resolution)),
                       fcl.CollisionObject(_geometry(s, self.cell_margin + self.resolution)),
                       fcl.CollisionObject(_geometry(s, 0.0)), _bounding_radius(s))

    def _adjacent(self, a: _Moving, b: _Moving) -> bool:
        if a.link == b.link:
            return True
        # the tool is bolted to the flange: adjacent to the last link only (not to link 5)
        last = self._last_link
        la = last if a.link == self.flange else a.link
        lb = last if b.link == self.flange else b.link
        if self.flange in (a.link, b.link):
            return la == lb
        if frozenset((la, lb)) in self._adj:
            return True
        # links two apart on the chain (link_i, link_i+2): their envelopes overlap around the link
        # between them and the manufacturer's joint limits keep the real parts apart
        return a.joint >= 0 and b.joint >= 0 and abs(a.joint - b.joint) == 2 and la != self.flange

    def _build_pairs(self, seed):
        n = len(self.moving)
        cand_self = [(i, k) for i in range(n) for k in range(i + 1, n)
                     if not self._adjacent(self.moving[i], self.moving[k])]
        kept = set(cand_self)
        for i, k in [(a, b) for a in range(n) for b in range(a + 1, n) if (a, b) not in kept]:
            self.excluded_pairs.append((self.moving[i].name, self.moving[k].name, "adjacent"))
        cand_static = [(i, s) for i in range(n) for s in range(len(self.static))]
        # robot pairs in contact in every sampled configuration touch by construction: exclude them (as MoveIt
        # does) and list them; a cell body in contact in every configuration is misplaced: refuse it
        rng = np.random.default_rng(seed)
        qs = rng.uniform(self.robot.q_min, self.robot.q_max, size=(40, len(self.robot.q_min)))
        always_self = np.ones(len(cand_self), bool)
        always_static = np.ones(len(cand_static), bool)
        always_object = np.full(len(self.moving), self.object is not None)
        for q in qs:
            self._place(q)
            for p, (i, k) in enumerate(cand_self):
                if always_self[p]:
                    always_self[p] = self._hit(self._sync(i, "nominal"), self._sync(k, "nominal"))
            for p, (i, s) in enumerate(cand_static):
                if always_static[p]:
                    always_static[p] = self._hit(self._sync(i, "nominal"), self.static[s][2])
            for k in np.flatnonzero(always_object):
                always_object[k] = self._hit(self._sync(int(k), "nominal"), self.object)
        for p in np.flatnonzero(always_self):
            i, k = cand_self[p]
            self.excluded_pairs.append((self.moving[i].name, self.moving[k].name, "touch in every configuration"))
        hits = {}
        for p in np.flatnonzero(always_static):
            i, s = cand_static[p]
            hits.setdefault(self.static[s][0], []).append(self.moving[i].name)
        for k in np.flatnonzero(always_object):
            hits.setdefault("the object mesh", []).append(self.moving[k].name)
        _refuse_overlaps(hits, self._base_overlaps(), len(qs))
        return [c for c, a in zip(cand_self, always_self) if not a], cand_static

    def _base_overlaps(self) -> dict:
        """{body: [base shapes it intersects]} for the obstacles and the object (the robot's fixed base stands on
        the table, so the table is not checked against it)."""
        bodies = [(n, nominal) for n, _, nominal in self.static if n != "table"]
        bodies += [("the object mesh", self.object)] if self.object is not None else []
        return base_overlaps(self.robot, bodies)

    # ------------------------------------------------------------------ placement
    def _place(self, q):
        """Forward kinematics (Pinocchio) at ``q`` and the pose of every moving shape (numpy).

        FCL objects get their transforms on demand (:meth:`_sync`), only for pairs the broad phase keeps.
        """
        pin, m, d = self._pin, self._model, self._data
        pin.forwardKinematics(m, d, q)
        poses = {ln: pin.updateFramePlacement(m, d, fid).homogeneous for ln, fid in self._fids.items()}
        self._poses = poses
        P = np.array([poses[ln] for ln in self._link_order])
        np.matmul(P[self._shape_link], self._H_shape, out=self._H)
        self._synced = set()
        return poses

    def _sync(self, k, which):
        key = (k, which)
        if key not in self._synced:
            getattr(self.moving[k], which).setTransform(_transform(self._H[k]))
            self._synced.add(key)
        return getattr(self.moving[k], which)

    def _object_near(self, obj: _ObjectIndex, C) -> np.ndarray:
        """(N, K) True where shape k at configuration n, inflated by margin + resolution, may touch the object: its
        bounding sphere meets the object's, and its nearest covering point is within its radius + the cover's."""
        return obj.cells.within(C, self._radii_near + obj.cover.radius, obj.centre, self._radii_near + obj.radius)

    def _hit(self, a, b) -> bool:
        res = fcl.CollisionResult()
        return fcl.collide(a, b, self._req, res) > 0

    # ------------------------------------------------------------------ queries
    def collisions(self, q: ArrayLike, first_only: bool = False) -> list[tuple[str, str]]:
        """Pairs (name, name) violating the safety rule at ``q`` (rad); empty when ``q`` is valid.

        A bounding-sphere test (numpy, all pairs at once), then for self pairs a bounding-box separating-axis
        test, select the pairs FCL has to look at.
        """
        self._place(np.asarray(q, float))
        c = self._centres
        out = []
        res = self.resolution
        if self._obj is not None:
            near = np.sqrt(np.sum((c - self._obj.centre) ** 2, axis=1)) <= self._radii_near + self._obj.radius
            # one configuration: a k-d tree query costs more than it saves
            for k in np.flatnonzero(near):
                if self._hit(self._sync(k, "near_object"), self.object):
                    out.append((self.moving[k].name, "object"))
                    if first_only:
                        return out
        if len(self._ps_i):
            gap = np.where(self._ps_table, c[self._ps_i, 2] - self._radii[self._ps_i] - res - self._st_z,
                           np.linalg.norm(c[self._ps_i] - self._st_c, axis=1) - self._radii[self._ps_i] - res - self._st_r)
            for p in np.flatnonzero(gap <= 0):
                i, s_ = self._pairs_static[p]
                if self._hit(self._sync(i, "near_cell" if s_ in self._static_mesh else "swept"), self.static[s_][1]):
                    out.append((self.moving[i].name, self.static[s_][0]))
                    if first_only:
                        return out
        if len(self._pp_i):
            close = pairs_close(self._H[None], self._pp_i, self._pp_k, self._radii, self._half_swept, 2 * res)[0]
            for p in np.flatnonzero(close):
                i, k = self._pairs_self[p]
                if self._hit(self._sync(i, "swept"), self._sync(k, "swept")):
                    out.append((self.moving[i].name, self.moving[k].name))
                    if first_only:
                        return out
        return out

    def tool_surely_hits_object(self, H_flange: ArrayLike) -> list[str | None]:
        """For flange poses ``H_flange`` (n, 4, 4) in RW: the name of a tool shape that surely violates the object
        margin there (an object vertex lies in a ball inside the shape inflated by margin + resolution, so
        :meth:`tool_collisions` reports it too), else None (undecided). Vectorised: a broad phase for many poses."""
        H_flange = np.asarray(H_flange, float).reshape(-1, 4, 4)
        out: list[str | None] = [None] * len(H_flange)
        if self._obj is None:
            return out
        inflate = self.margin + self.resolution
        for k, mv in enumerate(self.moving):
            if not mv.name.startswith("tool/"):
                continue
            c, r = inscribed_balls(mv.shape)
            H = H_flange @ self._H_shape[k]
            P = np.einsum("nij,mj->nmi", H[:, :3, :3], c) + H[:, None, :3, 3]
            d, _ = self._obj.tree.query(P.reshape(-1, 3), distance_upper_bound=float(r.max() + inflate))
            hit = np.any(d.reshape(len(H), len(c)) < r + inflate, axis=1)
            for i in np.flatnonzero(hit):
                out[i] = out[i] or mv.name
        return out

    def tool_collisions(self, H_flange: ArrayLike, first_only: bool = False) -> list[tuple[str, str]]:
        """Pairs (tool shape, body) violating the safety rule with the flange at ``H_flange`` (4x4 in RW),
        whatever the arm's joints: the tool's shapes against the object and the cell, with the same
        inflated shapes as :meth:`collisions` (the robot's links are not placed, so not checked). A pose
        with a pair here collides for every arm that could reach it."""
        H_flange = np.asarray(H_flange, float)
        tool = [k for k, mv in enumerate(self.moving) if mv.name.startswith("tool/")]
        H = H_flange[None] @ self._H_shape[tool]
        tip_first = np.argsort(-np.linalg.norm(H[:, :3, 3] - H_flange[:3, 3], axis=1), kind="stable")
        out: list[tuple[str, str]] = []
        self._synced = set()  # the transforms set here are not those of the last placed configuration
        for j in tip_first:
            mv = self.moving[tool[j]]
            bodies = [("object", mv.near_object, self.object)] if self.object is not None else []
            bodies += [(name, mv.near_cell if s_ in self._static_mesh else mv.swept, body)
                       for s_, (name, body, _) in enumerate(self.static)]
            for name, shape, body in bodies:
                shape.setTransform(_transform(H[j]))
                if self._hit(shape, body):
                    out.append((mv.name, name))
                    if first_only:
                        self._synced = set()
                        return out
        self._synced = set()
        return out

    def in_collision(self, q: ArrayLike) -> bool:
        """True when ``q`` violates the safety rule (margins included)."""
        return bool(self.collisions(q, first_only=True))

    def is_valid(self, q: ArrayLike) -> bool:
        """Joint limits respected and collision-free (used as OMPL state validity checker)."""
        q = np.asarray(q, float)
        if not np.all((q >= self.robot.q_min) & (q <= self.robot.q_max)):  # NaN: invalid
            return False
        return not self.in_collision(q)

    def segment_free(self, qa: ArrayLike, qb: ArrayLike) -> tuple[bool, np.ndarray | None]:
        """Certify the straight joint segment ``qa -> qb`` (see module docstring and :meth:`certify_path`).

        Returns (True, None) when free, else (False, first failing configuration).
        """
        qa = np.asarray(qa, float)
        qb = np.asarray(qb, float)
        for q in (qa, qb):
            if not np.all(np.isfinite(q)):
                return False, q
        dq = qb - qa
        total = SWEEP_SAFETY * float(self.reach_radii(qa[None])[0] @ np.abs(dq))
        n = int(min(200000, max(2, np.ceil(total / (FINE * self.resolution)) + 1)))
        return self.certify_path(lambda u: qa + np.asarray(u)[:, None] * dq, 0.0, 1.0, n)

    # ------------------------------------------------------------------ batched certification
    def _fk_batch(self, Q):
        """Vectorised forward kinematics of N configurations (numba, from the Pinocchio model's constant joint
        placements): joint placements (N, n, 4, 4) and shape poses (N, K, 4, 4)."""
        return frame_poses(self._joints, Q, self._shape_joint, self._shape_in_joint)

    def _radii_batch(self, oMi, H) -> np.ndarray:
        """r_j (N, n) as :meth:`reach_radii`, from batched joint placements and shape poses."""
        return axis_reach(oMi, H, self._joints.axes, self._radii, self._moved_by, 2 * self.resolution)

    def shape_poses(self, Q: ArrayLike) -> np.ndarray:
        """(N, K, 4, 4) poses in RW of the moving shapes (``moving`` order) at the configurations ``Q`` (N, n)
        (rad), by the vectorised forward kinematics the path certification uses."""
        return self._fk_batch(Q)[1]

    def reach_radii(self, Q: ArrayLike) -> np.ndarray:
        """(N, n) r_j (m) at each configuration of ``Q`` (N, n) (rad): the largest distance from joint j's axis to
        any point of a shape joint j moves, plus 2 * resolution. A joint step dq moves no point of the robot or
        tool further than SWEEP_SAFETY * r @ |dq| (see the module docstring)."""
        oMi, H = self._fk_batch(Q)
        return self._radii_batch(oMi, H)

    def configs_free(self, Q: ArrayLike) -> int:
        """Index of the first configuration of ``Q`` (N, 6) that is invalid (limits, collision), or -1.

        Forward kinematics per configuration, then one vectorised bounding-sphere broad phase over
        all configurations and pairs (self pairs also by their bounding boxes); FCL runs only on the pairs it keeps.
        """
        Q = np.asarray(Q, float)
        lo, hi = np.asarray(self.robot.q_min), np.asarray(self.robot.q_max)
        bad = np.flatnonzero(~np.all((Q >= lo) & (Q <= hi), axis=1))  # NaN: invalid
        first_bad = int(bad[0]) if bad.size else len(Q)
        N, K = len(Q), len(self.moving)
        H = np.empty((N, K, 4, 4))
        if first_bad:
            H[:first_bad] = self._fk_batch(Q[:first_bad])[1]
        C = H[:min(first_bad, N), :, :3, 3]
        res = self.resolution
        hit_obj = hit_st = hit_self = None
        if self._obj is not None:
            hit_obj = self._object_near(self._obj, C)
        if len(self._ps_i):
            hit_st = static_close(C, self._ps_i, self._radii, self._ps_table, self._st_z, self._st_c, self._st_r, res)
        if len(self._pp_i):
            hit_self = pairs_close(H[:min(first_bad, N)], self._pp_i, self._pp_k, self._radii, self._half_swept, 2 * res)
        return self._narrow_phase(H, hit_obj, hit_st, hit_self, -1 if first_bad == N else first_bad)

    def _narrow_phase(self, H, hit_obj, hit_st, hit_self, n_bad: int) -> int:
        """FCL on the pairs the broad phase kept, configuration by configuration (masks (N, pairs)); returns the
        first colliding configuration, else ``n_bad`` (the first one outside the joint limits, or -1)."""
        tests = []  # per kept pair, in the order checked: (configuration, which mask, column)
        for which, m in enumerate((hit_obj, hit_st, hit_self)):
            if m is not None and m.any():
                n, c = np.nonzero(m)
                tests.append(np.column_stack([n, np.full(len(n), which), c]))
        if not tests:
            return n_bad
        T = np.concatenate(tests)
        T = T[np.lexsort((T[:, 2], T[:, 1], T[:, 0]))].tolist()
        objects = [(m.near_object, m.near_cell, m.swept) for m in self.moving]
        static = [(self.static[s_][1], 1 if s_ in self._static_mesh else 2, i) for i, s_ in self._pairs_static]
        req, collide, result = self._req, fcl.collide, fcl.CollisionResult
        self._synced = set()  # the FCL objects get other transforms here: later queries place them again
        row, placed, Hn = -1, set(), H[0]

        def place(k, kind):
            o = objects[k][kind]
            if (k, kind) not in placed:
                o.setTransform(_transform(Hn[k]))
                placed.add((k, kind))
            return o

        for n, which, c in T:
            if n != row:  # a new configuration: shapes get its transforms when first needed
                row, placed, Hn = n, set(), H[n]
            if which == 0:
                a, b = place(c, 0), self.object
            elif which == 1:
                b, kind, i = static[c]
                a = place(i, kind)
            else:
                i, k = self._pairs_self[c]
                a, b = place(i, 2), place(k, 2)
            if collide(a, b, req, result()) > 0:
                return int(n)
        return n_bad

    def certify_path(self, fn: Callable[[np.ndarray], np.ndarray], u0: float, u1: float, n: int,
                     window: int = 25) -> tuple[bool, np.ndarray | None]:
        """Certify the continuous motion q = fn(u), u in [u0, u1] (``fn`` maps an array of u to (len, 6)).

        1. sample ``n`` values of u; reach radii r_j at every ``window``-th sample, widened over each window
           by twice the window's motion bound plus r times its joint travel (how much r_j can change);
        2. refine every step whose motion bound exceeds ``FINE`` x resolution;
        3. check a sample each time the accumulated bound crosses a multiple of (1 - FINE) x resolution,
           so that between two checks no point moves more than the resolution.

        Returns (True, None) or (False, the first failing configuration found).
        """
        u = np.linspace(u0, u1, max(2, int(n)))
        Q = fn(u)
        ci = np.arange(0, len(u), window)
        ci = ci if ci[-1] == len(u) - 1 else np.append(ci, len(u) - 1)
        Rc = self.reach_radii(Q[ci])
        step_win = np.minimum(np.searchsorted(ci, np.arange(len(u) - 1), side="right") - 1, len(ci) - 2)
        r_step = np.maximum(Rc[step_win], Rc[step_win + 1])
        dQ = np.abs(np.diff(Q, axis=0))
        b0 = np.einsum("ij,ij->i", dQ, r_step)
        Bw = np.bincount(step_win, weights=b0, minlength=len(ci) - 1)
        Tw = np.bincount(step_win, weights=dQ.sum(axis=1), minlength=len(ci) - 1)
        r_step = r_step + (2 * Bw[step_win] + Rc.max() * Tw[step_win])[:, None]
        b = SWEEP_SAFETY * np.einsum("ij,ij->i", dQ, r_step)
        big = b > FINE * self.resolution
        if big.any():  # refine the steps that move too much
            m = np.where(big, np.ceil(b / (FINE * self.resolution)).astype(int), 1)
            du = np.diff(u)
            rep = np.repeat(np.arange(len(du)), m)
            pos = np.arange(len(rep)) - np.repeat(np.cumsum(m) - m, m) + 1   # 1..m within each step
            u2 = np.concatenate([[u[0]], u[rep] + du[rep] * pos / m[rep]])
            Q = fn(u2)
            b = SWEEP_SAFETY * np.einsum("ij,ij->i", np.abs(np.diff(Q, axis=0)), r_step[rep])
        cum = np.concatenate([[0.0], np.cumsum(b)])
        level = np.floor(cum / ((1 - FINE) * self.resolution))
        idx = np.flatnonzero(np.diff(level) > 0) + 1  # increasing, in 1 .. len(Q) - 1
        idx = np.concatenate([[0], idx] if idx.size and idx[-1] == len(Q) - 1 else [[0], idx, [len(Q) - 1]])
        self.last_checks = len(idx)
        k = self.configs_free(Q[idx])
        if k >= 0:
            return False, Q[idx[k]]
        return True, None

    def clearance(self, q: ArrayLike) -> dict:
        """Distances (m) at ``q`` from robot + tool to the object, the cell and between checked self pairs.

        Uses the true (uninflated) shapes; a negative or zero value means contact.
        """
        self._place(np.asarray(q, float))
        out = {"object": np.inf, "cell": np.inf, "self": np.inf}
        if self.object is not None:
            for k in range(len(self.moving)):
                out["object"] = min(out["object"], self._dist(self._sync(k, "nominal"), self.object))
        for i, s in self._pairs_static:
            out["cell"] = min(out["cell"], self._dist(self._sync(i, "nominal"), self.static[s][2]))
        for i, k in self._pairs_self:
            out["self"] = min(out["self"], self._dist(self._sync(i, "nominal"), self._sync(k, "nominal")))
        return out

    @property
    def object_cover(self) -> float:
        """Cover radius (m) of the object's broad phase (0 without object): every point of the surface lies within
        it of a point that :meth:`cover_distance` measures."""
        return 0.0 if self._obj is None else self._obj.cover.radius

    def cover_distance(self, points: ArrayLike) -> np.ndarray:
        """(n,) distance (m) from each point (n, 3) in RW to the nearest point covering the object surface (its
        vertices and points on its long faces, :attr:`object_cover`; inf without object)."""
        P = np.atleast_2d(np.asarray(points, float))
        if self._obj is None:
            return np.full(len(P), np.inf)
        return self._obj.tree.query(P)[0]

    def near_object(self, points: ArrayLike, distance: float) -> np.ndarray:
        """(n,) bool: which of ``points`` (n, 3) in RW may lie within ``distance`` (m) of the object surface.

        Conservative: every surface point lies within :attr:`object_cover` of a covering point, so a point is
        "near" when its nearest covering point is within ``distance`` + that radius (all False without an object);
        exact for that test, mostly without k-d tree queries (:mod:`planner.motion.distance_cells`).
        """
        P = np.atleast_2d(np.asarray(points, float))
        if self._obj is None:
            return np.zeros(len(P), bool)
        return self._cover_within(P, np.full(len(P), distance + self._obj.cover.radius))

    def _cover_within(self, P: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """(n,) bool: the nearest covering point of P[i] is within limit[i] (m), exactly."""
        assert self._obj is not None
        return self._obj.cells.within(P, limit)

    def min_object_clearance(self, Q: ArrayLike) -> float:
        """min(object_clearance(q) for q in Q) (m; inf without object or configurations), computed in order of a
        cheap lower bound per configuration and stopped once that bound reaches the smallest distance found."""
        Q = np.asarray(Q, float).reshape(-1, len(self.robot.q_min))
        obj = self._obj
        if obj is None or not len(Q):
            return float("inf")
        d_v, _ = obj.tree.query(self.shape_poses(Q)[:, :, :3, 3])
        lb = np.min(d_v - obj.cover.radius - self._radii, axis=1) - 1e-9  # 1 nm: the two kinematics' rounding
        best = float("inf")
        for n in np.argsort(lb, kind="stable"):
            if lb[n] >= best:
                break
            best = min(best, self.object_clearance(Q[n], below=best))
        return best

    def object_clearance(self, q: ArrayLike, below: float = float("inf")) -> float:
        """Distance (m) from robot + tool to the object at ``q`` (inf without object); with ``below``, any value
        >= ``below`` may stand for a distance known to be at least that."""
        obj = self._obj
        if obj is None:
            return float("inf")
        self._place(np.asarray(q, float))
        # exact distances in order of a cheap lower bound (nearest covering point minus the cover radius and the
        # shape's bounding radius); stop once the bound exceeds the best distance found
        c = self._centres
        d_v, _ = obj.tree.query(c)
        lb = np.maximum(d_v - obj.cover.radius - self._radii, 0.0)
        best = float(below)
        for k in np.argsort(lb):
            if lb[k] >= best:
                break
            best = min(best, self._shape_object_distance(obj, int(k), best))
        return best

    def _shape_object_distance(self, obj: _ObjectIndex, k: int, best: float) -> float:
        """FCL distance (m) from moving shape k (true size, placed) to the object mesh, or a value >= ``best`` when
        it cannot be below it. The exact query runs on the triangles that can hold the closest point: with ``ub`` the
        distance from the shape to its nearest covering point (an upper bound), the closest point lies within ub of
        the shape, so a covering point of its face within ub + cover. Only the points within that of the shape's
        bounding ball are measured: those within ub0 + cover + radius of its centre, with ub0 the distance to the
        centre's nearest point (>= ub)."""
        shape, H, c = self.moving[k].shape, self._H[k], self._H[k][:3, 3]
        ub0 = float(point_distance(shape, H, obj.cover.points[obj.tree.query(c)[1]][None])[0])
        idx = np.asarray(obj.tree.query_ball_point(c, ub0 + obj.cover.radius + self._radii[k] + 1e-12), np.int64)
        d = point_distance(shape, H, obj.cover.points[idx])
        ub = float(d.min())
        if ub - obj.cover.radius >= best:  # every surface point is within cover of a point
            return ub - obj.cover.radius
        target = obj.body
        if ub > 0:  # not touching: a BVH of the few candidate triangles is much cheaper to query than the whole mesh
            faces = obj.cover.faces_of(idx[d <= ub + obj.cover.radius])  # the candidate faces, in face order
            if len(faces) < COMPACT_FRACTION * len(obj.faces):  # else building the BVH costs more than the mesh query
                tri = obj.faces[faces]
                used, local = np.unique(tri, return_inverse=True)  # only the vertices these triangles use, in order
                target = fcl.CollisionObject(mesh_bvh(obj.vertices[used], local.reshape(tri.shape)), fcl.Transform())
        return self._dist(self._sync(k, "nominal"), target)

    def _dist(self, a, b) -> float:
        res = fcl.DistanceResult()
        return float(fcl.distance(a, b, self._dreq, res))

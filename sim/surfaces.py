"""Test surfaces for coverage planning at the object site: a forearm-like half-cylinder, a sheet with
bumps and a real scan (the Stanford bunny) placed on the table. Meshes in RW metres, outward normals.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from robots.typing import ArrayLike, PathLike

from .errors import SimInputError, bad_input


def _site(site) -> np.ndarray:
    if site is None:
        import robots

        site = robots.default_cell().object_site
    s = np.asarray(site, float)
    if s.shape != (3,) or not np.all(np.isfinite(s)):
        raise bad_input(SimInputError, "site", site, "give a point (x, y, z_table) in metres")
    return s


def _grid_faces(n_u: int, n_v: int) -> np.ndarray:
    idx = np.arange(n_u * n_v).reshape(n_u, n_v)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def _bumps(rng, n: int, lo, hi, amp, sigma):
    return [(rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(*amp), rng.uniform(*sigma))
            for _ in range(n)]


def forearm(radius: float = 0.035, length: float = 0.12, n_bumps: int = 4, bump_height: float = 0.002,
            resolution: float = 0.001, site: ArrayLike | None = None, seed: int = 0) -> trimesh.Trimesh:
    """Half-cylinder of ``radius`` lying on the table along y, ``length`` long, with ``n_bumps`` gentle
    Gaussian bumps (height up to ``bump_height``, sigma 8-14 mm) on its skin; open at the ends and below."""
    rng = np.random.default_rng(seed)
    s = _site(site)
    n_t = int(np.ceil(np.pi * radius / resolution)) + 1
    n_y = int(np.ceil(length / resolution)) + 1
    T, Y = np.meshgrid(np.linspace(0.0, np.pi, n_t), np.linspace(-length / 2, length / 2, n_y), indexing="ij")
    arc = T * radius
    r = np.full_like(T, radius)
    for cu, cy, a, sg in _bumps(rng, n_bumps, (0.3 * np.pi * radius, -length / 3), (0.7 * np.pi * radius, length / 3),
                                (0.5 * bump_height, bump_height), (0.008, 0.014)):
        r += a * np.exp(-((arc - cu) ** 2 + (Y - cy) ** 2) / (2 * sg * sg))
    V = np.column_stack([(r * np.cos(T)).ravel(), Y.ravel(), (r * np.sin(T)).ravel()]) + s
    return trimesh.Trimesh(V, _grid_faces(n_t, n_y), process=True)  # wound for outward normals


def bumpy_sheet(size: float = 0.10, bump_height: float = 0.008, n_bumps: int = 6, sigma: float = 0.012,
                base_height: float = 0.01, resolution: float = 0.001, site: ArrayLike | None = None,
                seed: int = 0) -> trimesh.Trimesh:
    """Square height field ``size`` wide, ``base_height`` above the table, with ``n_bumps`` Gaussian bumps
    ``bump_height`` high and ``sigma`` wide (slopes up to ~0.6 * bump_height / sigma: 22 deg by default)."""
    rng = np.random.default_rng(seed)
    s = _site(site)
    n = int(np.ceil(size / resolution)) + 1
    x = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = np.full_like(X, base_height)
    for cx, cy, a, sg in _bumps(rng, n_bumps, (-size / 3, -size / 3), (size / 3, size / 3),
                                (bump_height, bump_height), (sigma, sigma)):
        Z += a * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * sg * sg))
    V = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]) + s
    return trimesh.Trimesh(V, _grid_faces(n, n)[:, ::-1], process=True)  # wound for normals up (+z)


def bunny_on_site(path: PathLike, size: float = 0.10, site: ArrayLike | None = None,
                  upright: bool = False) -> trimesh.Trimesh:
    """The mesh at ``path`` (metres) scaled so that its largest extent is ``size`` (m), standing on the
    table at ``site`` (lowest point on the table top, centred in x and y). ``upright``: turned +90 deg about
    x first, so that a y-up scan (the Stanford bunny) stands on its feet; else it lies as scanned. Not
    repaired: planner.load_mesh does that with ``repair=True``."""
    p = Path(path)
    if not p.is_file():
        raise bad_input(SimInputError, "mesh path", str(p), "give an existing mesh file (e.g. shared/data/bunny.ply)")
    m = trimesh.load(str(p), force="mesh")
    if not isinstance(m, trimesh.Trimesh):
        raise bad_input(SimInputError, "mesh", str(p), "the file holds no triangle mesh")
    s = _site(site)
    if upright:
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0]))
    m.apply_scale(size / float(np.max(m.extents)))
    lo, hi = m.bounds
    m.apply_translation([s[0] - (lo[0] + hi[0]) / 2, s[1] - (lo[1] + hi[1]) / 2, s[2] - lo[2]])
    return m

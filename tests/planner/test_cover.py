"""The points covering an object surface: every surface point within the cover radius of a point on its face."""

import numpy as np
import pytest
import trimesh

from planner.motion.cover import surface_cover


def _mesh_with_slivers_and_wide_faces() -> trimesh.Trimesh:
    """A fan of 40 slivers (60 mm long, 0.3 to 1.4 mm wide), one wide 50 mm triangle and a fine icosphere."""
    a = np.linspace(0.0, 0.9, 41)
    fan_v = np.vstack([[0, 0, 0], np.column_stack([0.06 * np.cos(a), 0.06 * np.sin(a), np.zeros_like(a)])])
    fan_f = np.column_stack([np.zeros(40, int), np.arange(1, 41), np.arange(2, 42)])
    wide = trimesh.Trimesh([[0, 0, 0.01], [0.05, 0, 0.01], [0.02, 0.045, 0.02]], [[0, 1, 2]], process=False)
    ball = trimesh.creation.icosphere(2, 0.01)
    ball.apply_translation([0.1, 0, 0])
    fan = trimesh.Trimesh(fan_v, fan_f, process=False)
    return trimesh.util.concatenate([fan, wide, ball])


def _points_on_faces(mesh, n, rng):
    """(points (n, 3) uniform on the surface, their faces) plus every face's corners and edge midpoints."""
    P, F = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(1 << 31)))
    tri = mesh.triangles
    mids = 0.5 * (tri + tri[:, [1, 2, 0]])
    faces = np.arange(len(tri))
    return (np.vstack([P, tri.reshape(-1, 3), mids.reshape(-1, 3)]),
            np.concatenate([F, np.repeat(faces, 3), np.repeat(faces, 3)]))


@pytest.mark.parametrize("spacing", [0.001, 0.002, 0.005])
def test_every_surface_point_lies_within_the_radius_of_a_point_on_its_face(spacing):
    mesh = _mesh_with_slivers_and_wide_faces()
    cov = surface_cover(mesh.vertices, mesh.faces, spacing)
    assert cov.radius <= spacing
    assert cov.radius < 0.5 * float(mesh.edges_unique_length.max())  # the vertices alone: 60 mm
    P, F = _points_on_faces(mesh, 20000, np.random.default_rng(1))
    worst = 0.0
    for face in np.unique(F):  # the nearest covering point among those on the same face
        mask = _on_face(cov, face)
        d = np.linalg.norm(P[F == face][:, None] - cov.points[mask][None], axis=2).min(axis=1)
        worst = max(worst, float(d.max()))
    assert worst <= cov.radius + 1e-12
    assert len(cov.points) < 4 * len(mesh.vertices) + 20 * mesh.area / spacing ** 2


def _on_face(cov, face):
    """(n,) bool: the covering points that lie on ``face`` by their face table."""
    counts = np.diff(cov.indptr)
    owner = np.repeat(np.arange(len(counts)), counts)
    return np.isin(np.arange(len(counts)), owner[cov.face_index == face])


def test_faces_of_lists_each_points_faces():
    mesh = _mesh_with_slivers_and_wide_faces()
    cov = surface_cover(mesh.vertices, mesh.faces, 0.002)
    n = len(mesh.vertices)
    np.testing.assert_array_equal(cov.faces_of([0]), np.flatnonzero(np.any(mesh.faces == 0, axis=1)))
    np.testing.assert_array_equal(cov.points[:n], mesh.vertices)
    extra = np.arange(n, len(cov.points))
    assert len(extra) and all(len(cov.faces_of([i])) == 1 for i in extra[:50])
    for i in extra[::97]:  # a point made for a face lies on it
        (f,) = cov.faces_of([i])
        closest = trimesh.triangles.closest_point(mesh.triangles[[f]], cov.points[[i]])
        assert np.linalg.norm(closest[0] - cov.points[i]) < 1e-12
    both = cov.faces_of([0, extra[0]])
    assert set(both) == set(cov.faces_of([0])) | set(cov.faces_of([extra[0]]))


def test_degenerate_faces_keep_a_finite_radius():
    """A face whose corners coincide and a zero-area sliver along a 40 mm edge: the radius stays finite and covers
    the sliver's edge."""
    v = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0.04, 0, 0], [0.02, 0, 0]], float)
    cov = surface_cover(v, np.array([[0, 1, 2], [0, 3, 4]]), 0.002)
    assert np.isfinite(cov.radius) and cov.radius <= 0.002
    x = np.column_stack([np.linspace(0, 0.04, 401), np.zeros(401), np.zeros(401)])
    d = np.linalg.norm(x[:, None] - cov.points[None], axis=2).min(axis=1)
    assert d.max() <= cov.radius + 1e-12


def test_a_bad_spacing_is_refused():
    mesh = trimesh.creation.box((0.01, 0.01, 0.01))
    for bad in (0.0, -0.001, float("nan")):
        with pytest.raises(ValueError, match="spacing"):
            surface_cover(mesh.vertices, mesh.faces, bad)

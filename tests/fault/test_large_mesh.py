"""A mesh far finer than the scan field needs: ``plan``/``check`` decimate it to the field's resolution (the
deviation measured and printed), or refuse it with the numbers; every stage is announced with its counts."""
import json

import numpy as np
import pytest
import trimesh

import robots

from .fault_helpers import run_cli

RADIUS = 0.05  # m, the sphere the cap is cut from


def sphere_cap_grid(n_faces: int, half: float) -> trimesh.Trimesh:
    """A (2 half)^2 square cap of a sphere of RADIUS as a regular grid of about ``n_faces`` faces, at the cell's
    object site (centre of the sphere at the returned ``metadata["centre"]``)."""
    k = int(np.sqrt(n_faces / 2)) + 1
    x = np.linspace(-half, half, k)
    X, Y = np.meshgrid(x, x)
    V = np.c_[X.ravel(), Y.ravel(), np.sqrt(RADIUS ** 2 - X.ravel() ** 2 - Y.ravel() ** 2)]
    i = np.arange(k * k).reshape(k, k)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    m = trimesh.Trimesh(V, np.r_[np.c_[a, b, d], np.c_[a, d, c]], process=False)
    centre = np.asarray(robots.default_cell().object_site, float) + [0, 0, 0.03 - RADIUS]
    m.apply_translation(centre)
    m.metadata["centre"] = centre
    return m


@pytest.fixture(scope="module")
def fine_cap(tmp_path_factory):
    m = sphere_cap_grid(420_000, 0.004)  # 8 x 8 mm in 420k faces: 0.02 mm edges where 0.5 mm do
    path = tmp_path_factory.mktemp("large") / "fine_cap.ply"
    m.export(path)
    return path, m


def test_vertex_clustering_keeps_the_outline_and_the_surface():
    from planner.coverage.resolution import cluster_vertices

    m = sphere_cap_grid(50_000, 0.004)
    c = cluster_vertices(m, 0.00025)
    assert len(c.faces) < len(m.faces) / 10
    r = np.linalg.norm(c.vertices - m.metadata["centre"], axis=1)
    assert np.abs(r - RADIUS).max() < 5e-6  # cell means of a smooth surface stay on it
    outline = m.vertices[np.unique(m.edges_sorted[trimesh.grouping.group_rows(m.edges_sorted, require_count=1)])]
    kept = {tuple(v) for v in np.round(c.vertices, 12)}
    assert len(outline) > 100 and all(tuple(v) in kept for v in np.round(outline, 12))


def test_planning_mesh_of_a_fine_cap_is_within_the_bound_of_the_true_sphere(fine_cap):
    from planner.coverage.resolution import MAX_DEVIATION, planning_mesh, target_faces

    _, m = fine_cap
    out, fig = planning_mesh(m, fov=0.010, max_faces=100_000)
    assert fig["decimated"] and fig["method"] == "vertex clustering + quadric"
    assert fig["faces"] <= 1.05 * target_faces(m, 0.010)
    r = np.linalg.norm(out.vertices - m.metadata["centre"], axis=1)
    assert np.abs(r - RADIUS).max() <= MAX_DEVIATION  # ground truth: the sphere
    assert fig["max_deviation_m"] <= MAX_DEVIATION
    assert out.area == pytest.approx(m.area, rel=0.01)
    assert out.is_winding_consistent


def test_check_decimates_a_fine_mesh_and_announces_every_stage(fine_cap, monkeypatch):
    path, m = fine_cap
    monkeypatch.delenv("OCT6D_QUIET", raising=False)
    code, out, err = run_cli("check", path)
    assert code == 0, err
    first = out.splitlines()[0]
    assert first.startswith(f"mesh decimated from {len(m.faces):,} to ") and "max deviation" in first, out
    from planner.coverage.resolution import MAX_DEVIATION

    assert "under the OCT's axial resolution" in first or f"under the {1e6 * MAX_DEVIATION:.0f} um" in first
    stages = [ln for ln in err.splitlines() if ln.startswith("[")]
    assert [s.split("]")[0] for s in stages] == ["[1/4", "[2/4", "[3/4", "[4/4"], err
    assert f"{len(m.faces):,} faces" in err  # the counts each stage works on
    assert "patches planned" in err


def test_json_says_what_was_decimated_and_a_too_large_surface_is_refused_with_the_numbers(tmp_path):
    path = tmp_path / "cap.ply"
    m = sphere_cap_grid(20_000, 0.004)
    m.export(path)
    code, out, err = run_cli("check", path, "--max-faces", "5000", "--json")
    assert code == 0, err
    from planner.coverage.resolution import MAX_DEVIATION, target_faces

    res = json.loads(out)["mesh"]
    assert res["decimated"] and res["faces_in"] == len(m.faces) and res["faces"] <= 1.05 * target_faces(m, 0.010)
    assert res["max_deviation_m"] <= MAX_DEVIATION
    code, out, err = run_cli("check", path, "--max-faces", "200", "--json")
    assert code == 2
    msg = json.loads(out)["error"]["message"]
    assert "needs" in msg and "faces" in msg and "--max-faces" in msg and "max_faces" not in msg.replace("--max-faces", "")
    code, _, err = run_cli("check", path, "--max-faces", "0")
    assert code == 2 and "--max-faces" in err

"""Tests for meshfilters.core.planarity (the paper's planarity l_i, Sec. 4.2)."""
import ast
import pathlib

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

from meshfilters.core import planarity as planarity_module
from meshfilters.core.planarity import (
    planarity,
    planarity_from_neighbours,
    planarity_radius,
    planarity_reference,
    radius_neighbours,
)
from meshfilters.core.topology import vertex_normals


# ----------------------------------------------------------------- meshes

def grid_mesh(nx, ny, h):
    xs, ys = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    d, e = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.r_[np.c_[a, b, e], np.c_[a, e, d]].astype(np.int32)
    return v, faces


def jittered_delaunay(n_side, seed, h=0.3):
    """Irregular planar triangulation (z = 0) of a jittered n_side^2 grid."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(n_side) * h, np.arange(n_side) * h)
    xy = np.c_[xs.ravel(), ys.ravel()] + rng.uniform(-0.35 * h, 0.35 * h, (n_side ** 2, 2))
    faces = Delaunay(xy).simplices.astype(np.int64)
    return np.c_[xy, np.zeros(len(xy))], faces


def noisy_bump_mesh(seed=0, offset=0.0):
    v, faces = jittered_delaunay(45, seed)            # 2025 vertices, ~13 mm square
    rng = np.random.default_rng(seed + 100)
    centre = v[:, :2].mean(axis=0)
    r2 = ((v[:, :2] - centre) ** 2).sum(axis=1)
    v[:, 2] = 1.5 * np.exp(-r2 / 4.0) + rng.normal(0, 0.05, len(v))
    return v + offset, faces


def polar_cap(radius, m1, a1, m2, a2, inside=False):
    """Apex + ring 1 (m1 points, polar angle a1) + ring 2 (m2 points, angle a2)
    on a sphere; the apex's 1-ring is ring 1 and its 2-ring rings 1 and 2."""
    def ring(m, polar, phase):
        az = 2 * np.pi * (np.arange(m) + phase) / m
        return radius * np.c_[np.sin(polar) * np.cos(az), np.sin(polar) * np.sin(az),
                              np.full(m, np.cos(polar))]
    v = np.r_[[[0.0, 0.0, radius]], ring(m1, a1, 0.0), ring(m2, a2, 0.5)]
    r1 = 1 + np.arange(m1)
    r2 = 1 + m1 + np.arange(m2)
    faces = [[0, r1[k], r1[(k + 1) % m1]] for k in range(m1)]
    # zipper between the rings by azimuth (ring 2 is offset by half a step)
    i = j = 0
    while i < m1 or j < m2:
        next1 = (i + 1) / m1
        next2 = (j + 1.5) / m2
        if j >= m2 or (i < m1 and next1 <= next2):
            faces.append([r1[i % m1], r2[j % m2], r1[(i + 1) % m1]])
            i += 1
        else:
            faces.append([r1[i % m1], r2[j % m2], r2[(j + 1) % m2]])
            j += 1
    faces = np.array(faces, dtype=np.int32)
    # orient every face outwards (normal . centroid > 0)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = (fn * tri.mean(axis=1)).sum(axis=1) < 0
    faces[flip] = faces[flip][:, ::-1]
    if inside:
        faces = faces[:, ::-1].copy()
    return v, faces


def step_mesh(height=1.0, h=0.25, nx=41, ny=25):
    """Plane z = 0 for x <= 5 and a plateau z = height for x > 5 (sharp edge)."""
    v, faces = grid_mesh(nx, ny, h)
    x0 = 5.0
    v[:, 2] = np.where(v[:, 0] > x0 + 1e-9, height, 0.0)
    return v, faces, x0


def readonly(*arrays):
    out = []
    for a in arrays:
        a = np.array(a)
        a.flags.writeable = False
        out.append(a)
    return out


# ------------------------------------------------------------ vs reference

@pytest.mark.parametrize("rings", [1, 2, 3])
@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_matches_reference_on_noisy_irregular_mesh(rings, offset):
    v, faces = noisy_bump_mesh(offset=offset)
    got = planarity(v, faces, rings=rings)
    want = planarity_reference(v, faces, rings=rings)
    assert got.shape == (len(v),) and got.dtype == np.float64
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert np.abs(want).max() > 0.05  # the comparison is not vacuous


def test_radius_matches_reference_on_noisy_irregular_mesh():
    v, faces = noisy_bump_mesh(seed=3, offset=1e3)
    nrm = vertex_normals(v, faces)
    got = planarity_radius(v, nrm, 0.8)
    want = planarity_reference(v, faces, normals=nrm, radius=0.8)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # the precomputed-neighbourhood path gives the identical result
    nb = radius_neighbours(v, 0.8)
    np.testing.assert_array_equal(planarity_radius(v, nrm, 0.8, neighbours=nb), got)


def test_reference_normals_agree_with_vertex_normals():
    v, faces = noisy_bump_mesh(seed=5)
    nrm = vertex_normals(v, faces)
    np.testing.assert_allclose(planarity(v, faces, normals=nrm),
                               planarity_reference(v, faces), rtol=0, atol=1e-9)


# ----------------------------------------------------------------- plane

@pytest.mark.parametrize("seed", [0, 1])
def test_plane_is_zero_in_any_pose(seed):
    v, faces = jittered_delaunay(20, seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    v = v @ rot.T + np.array([1e3, -2e3, 1.5e3])
    for rings in (1, 2, 3):
        np.testing.assert_allclose(planarity(v, faces, rings=rings), 0.0, atol=1e-9)
    nrm = vertex_normals(v, faces)
    for radius in (0.5, 1.0):
        np.testing.assert_allclose(planarity_radius(v, nrm, radius), 0.0, atol=1e-9)


# ---------------------------------------------------------------- sphere

CAPS = [(6, 12), (5, 7), (8, 8)]


@pytest.mark.parametrize("m1, m2", CAPS)
def test_sphere_cap_apex_exact(m1, m2):
    big_r, a1, a2 = 7.0, 0.15, 0.3
    v, faces = polar_cap(big_r, m1, a1, m2, a2)
    expected_2 = big_r - (m1 * big_r * np.cos(a1) + m2 * big_r * np.cos(a2)) / (m1 + m2)
    expected_1 = big_r * (1 - np.cos(a1))
    l2 = planarity(v, faces, rings=2)[0]
    l1 = planarity(v, faces, rings=1)[0]
    assert l2 > 0 and l1 > 0
    np.testing.assert_allclose(l2, expected_2, rtol=1e-12)
    np.testing.assert_allclose(l1, expected_1, rtol=1e-12)
    np.testing.assert_allclose(planarity_reference(v, faces, rings=2)[0], expected_2, rtol=1e-12)
    # metric balls: between the two ring distances -> ring 1 only; beyond -> both
    nrm = vertex_normals(v, faces)
    d1, d2 = 2 * big_r * np.sin(a1 / 2), 2 * big_r * np.sin(a2 / 2)
    np.testing.assert_allclose(planarity_radius(v, nrm, (d1 + d2) / 2)[0], expected_1, rtol=1e-12)
    np.testing.assert_allclose(planarity_radius(v, nrm, 1.01 * d2)[0], expected_2, rtol=1e-12)


@pytest.mark.parametrize("m1, m2", CAPS)
def test_sphere_cap_inside_is_negative(m1, m2):
    big_r, a1, a2 = 7.0, 0.15, 0.3
    v, faces = polar_cap(big_r, m1, a1, m2, a2, inside=True)
    expected_2 = big_r - (m1 * big_r * np.cos(a1) + m2 * big_r * np.cos(a2)) / (m1 + m2)
    np.testing.assert_allclose(planarity(v, faces, rings=2)[0], -expected_2, rtol=1e-12)
    np.testing.assert_allclose(planarity(v, faces, rings=1)[0],
                               -big_r * (1 - np.cos(a1)), rtol=1e-12)
    # same through explicit inward normals on the outward mesh
    v_out, f_out = polar_cap(big_r, m1, a1, m2, a2)
    inward = -vertex_normals(v_out, f_out)
    np.testing.assert_allclose(planarity(v_out, f_out, normals=inward)[0], -expected_2, rtol=1e-12)


def test_sphere_cap_rotated_and_offset():
    big_r, a1, a2, m1, m2 = 7.0, 0.15, 0.3, 6, 12
    v, faces = polar_cap(big_r, m1, a1, m2, a2)
    rot = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    v = v @ rot.T + 1e3
    expected_2 = big_r - (m1 * big_r * np.cos(a1) + m2 * big_r * np.cos(a2)) / (m1 + m2)
    np.testing.assert_allclose(planarity(v, faces, rings=2)[0], expected_2, rtol=1e-10)


# ------------------------------------------------------------------ step

def test_step_signs():
    v, faces, x0 = step_mesh()
    x, y = v[:, 0], v[:, 1]
    inner = (y > 0.6) & (y < v[:, 1].max() - 0.6)       # away from the mesh border
    top = inner & np.isclose(x, x0 + 0.25)
    foot = inner & np.isclose(x, x0)
    nrm = vertex_normals(v, faces)
    # 2 rings reach 0.5 mm in x; the metric ball must be larger than the wall
    # (1 mm) to see across it: a 0.6 mm ball at the top edge sees only plateau
    results = {
        "rings=2": (planarity(v, faces, rings=2), 0.5),
        "radius": (planarity_radius(v, nrm, 1.5), 1.5),
    }
    np.testing.assert_allclose(planarity_radius(v, nrm, 0.6)[top], 0.0, atol=1e-12)
    for name, (l, reach) in results.items():
        far = inner & ((x < x0 - reach - 0.1) | (x > x0 + 0.25 + reach + 0.1))
        assert (l[top] > 0.1).all(), name
        assert (l[foot] < -0.1).all(), name
        np.testing.assert_allclose(l[far], 0.0, atol=1e-12, err_msg=name)


def test_noisy_step_is_visible_with_metric_radius():
    # 0.4 mm step, 0.08 mm noise, 0.3 mm sampling, 1 mm radius
    rng = np.random.default_rng(7)
    v, faces = grid_mesh(60, 40, 0.3)
    x0 = 9.0
    v[:, 2] = np.where(v[:, 0] > x0 + 1e-9, 0.4, 0.0) + rng.normal(0, 0.08, len(v))
    l = planarity_radius(v, vertex_normals(v, faces), 1.0)
    inner = (v[:, 1] > 1.5) & (v[:, 1] < v[:, 1].max() - 1.5)
    top = inner & np.isclose(v[:, 0], x0 + 0.3)
    foot = inner & np.isclose(v[:, 0], x0)
    far = inner & (np.abs(v[:, 0] - x0) > 2.0) & (v[:, 0] > 1.5) & (v[:, 0] < v[:, 0].max() - 1.5)
    assert np.median(l[top]) > 0.1
    assert np.median(l[foot]) < -0.1
    assert abs(np.median(l[far])) < 0.02


# ------------------------------------------------------------ conventions

def test_fewer_than_three_neighbours_and_zero_normals_give_zero():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.3], [5, 5, 5.0]])
    faces = np.array([[0, 1, 2]])
    assert (planarity(v, faces, rings=3) == 0).all()
    assert (planarity_reference(v, faces) == 0).all()
    assert (planarity_radius(v, np.tile([0, 0, 1.0], (4, 1)), 100.0)[:3] != 0).any()
    assert (planarity_radius(v, np.zeros((4, 3)), 100.0) == 0).all()


def test_collinear_neighbours_use_plane_closest_to_vertex_normal():
    # vertex 0 above a straight line of neighbours 1-2-3 (on the x axis)
    v = np.array([[0.2, 1.0, 0.5], [-1, 0, 0], [0, 0, 0], [1.5, 0, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    nrm = np.array([[0.0, -1.0, 2.0]] * 4)
    got = planarity(v, faces, normals=nrm, rings=1)[0]
    # plane contains the x axis, normal = normal projected off the x axis
    m = nrm[0] / np.linalg.norm(nrm[0])
    centroid = v[1:].mean(axis=0)
    np.testing.assert_allclose(got, (v[0] - centroid) @ m, rtol=1e-12)
    np.testing.assert_allclose(planarity_reference(v, faces, normals=nrm, rings=1)[0], got,
                               rtol=1e-12)


def test_planarity_from_neighbours_ignores_diagonal_zeros_and_weights():
    v, faces = noisy_bump_mesh(seed=2)
    nrm = vertex_normals(v, faces)
    nb = radius_neighbours(v, 0.7)
    n = len(v)
    weighted = (nb.astype(float) * 3.0 + sp.identity(n)).tocsr()
    coo = weighted.tocoo()
    with_zeros = sp.csr_matrix((np.r_[coo.data, 0.0, 0.0],
                                (np.r_[coo.row, 0, 1], np.r_[coo.col, n - 1, n - 2])),
                               shape=(n, n))
    want = planarity_radius(v, nrm, 0.7)
    np.testing.assert_array_equal(planarity_from_neighbours(v, nrm, weighted), want)
    np.testing.assert_allclose(planarity_from_neighbours(v, nrm, with_zeros), want, atol=1e-15)


def test_radius_neighbours_structure():
    v, _ = jittered_delaunay(10, 4)
    v = np.r_[v, v[:1]]                                 # a coincident duplicate
    nb = radius_neighbours(v, 0.5)
    d = np.sqrt(((v[:, None] - v[None]) ** 2).sum(-1))
    expected = d <= 0.5
    np.fill_diagonal(expected, False)
    assert nb.dtype == bool and (nb.toarray() == expected).all()
    assert nb[0, len(v) - 1]


# --------------------------------------------------------- inputs, errors

def test_inputs_not_modified():
    v, faces = noisy_bump_mesh(seed=4, offset=1e3)
    nrm = vertex_normals(v, faces)
    v_ro, f_ro, n_ro = readonly(v, faces, nrm)
    planarity(v_ro, f_ro)
    planarity(v_ro, f_ro, normals=n_ro, rings=3)
    planarity_radius(v_ro, n_ro, 0.7)
    nb = radius_neighbours(v_ro, 0.7)
    state = (nb.data.copy(), nb.indices.copy(), nb.indptr.copy())
    planarity_radius(v_ro, n_ro, 0.7, neighbours=nb)
    planarity_reference(v_ro[:200], f_ro[(f_ro < 200).all(axis=1)])
    assert (v_ro == v).all() and (f_ro == faces).all() and (n_ro == nrm).all()
    assert all((a == b).all() for a, b in zip(state, (nb.data, nb.indices, nb.indptr)))


def test_invalid_inputs():
    v, faces = grid_mesh(4, 4, 1.0)
    nrm = vertex_normals(v, faces)
    with pytest.raises(ValueError, match=r"faces must be \(f, 3\) integer indices into vertices, "
                                         r"got shape \(5, 4\)"):
        planarity(v, np.zeros((5, 4), np.int32))
    with pytest.raises(ValueError, match=r"got indices in \[0, 16\] for 16 vertices"):
        planarity(v, np.r_[faces, [[0, 1, 16]]])
    with pytest.raises(ValueError, match=r"vertices must be an \(n, 3\) float array, got shape \(16, 2\)"):
        planarity(v[:, :2], faces)
    with pytest.raises(ValueError, match=r"normals must be an \(n, 3\) float array with n = 16"):
        planarity(v, faces, normals=nrm[:-1])
    with pytest.raises(ValueError, match="rings must be an integer >= 1"):
        planarity(v, faces, rings=0)
    with pytest.raises(ValueError, match="radius must be a positive finite number"):
        planarity_radius(v, nrm, -1.0)
    with pytest.raises(ValueError, match="radius must be a positive finite number"):
        planarity_radius(v, nrm, np.inf)
    with pytest.raises(ValueError, match=r"neighbours must be a scipy.sparse \(n, n\) matrix"):
        planarity_radius(v, nrm, 1.0, neighbours=sp.identity(5, format="csr"))
    with pytest.raises(ValueError, match="non-finite"):
        planarity_radius(v, np.full_like(nrm, np.nan), 1.0)


def test_module_does_not_import_pymeshlab():
    source = pathlib.Path(planarity_module.__file__).read_text()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            assert not any(a.name.split(".")[0] == "pymeshlab" for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert (node.module or "").split(".")[0] != "pymeshlab"

"""Tests for meshfilters.core.topology (sparse mesh connectivity)."""
import ast
import pathlib

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import Delaunay

from meshfilters.core import topology
from meshfilters.core.topology import (
    boundary_vertices,
    connected_components,
    dilate,
    erode,
    k_ring,
    vertex_adjacency,
    vertex_normals,
)


def grid_faces(nx, ny, pattern="main"):
    """Faces of an nx-by-ny vertex grid, vertex index = row * nx + col.

    pattern "main": every cell split along (r, c)-(r+1, c+1);
    "anti": along (r, c+1)-(r+1, c); "jack": diagonals through the centre of
    a 3x3 grid (union-jack).
    """
    idx = np.arange(nx * ny).reshape(ny, nx)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    d = idx[1:, :-1].ravel()
    e = idx[1:, 1:].ravel()
    if pattern == "main":
        faces = np.r_[np.c_[a, b, e], np.c_[a, e, d]]
    elif pattern == "anti":
        faces = np.r_[np.c_[a, b, d], np.c_[b, e, d]]
    elif pattern == "jack":
        assert nx == ny == 3
        faces = np.array([[0, 1, 4], [0, 4, 3],     # cell (0,0): diagonal 0-4
                          [1, 2, 4], [2, 5, 4],     # cell (0,1): diagonal 2-4
                          [3, 4, 6], [4, 7, 6],     # cell (1,0): diagonal 6-4
                          [4, 5, 8], [4, 8, 7]])    # cell (1,1): diagonal 4-8
    else:
        raise AssertionError(pattern)
    return faces.astype(np.int32)


def grid_vertices(nx, ny, h=1.0):
    xs, ys = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)
    return np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]


def delaunay_mesh(n_side=12, seed=1):
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(n_side), np.arange(n_side))
    xy = np.c_[xs.ravel(), ys.ravel()] + rng.uniform(-0.3, 0.3, (n_side * n_side, 2))
    tri = Delaunay(xy)
    return np.c_[xy, np.zeros(len(xy))], tri.simplices.astype(np.int64)


def readonly(*arrays):
    out = []
    for a in arrays:
        a = np.array(a)
        a.flags.writeable = False
        out.append(a)
    return out


# -------------------------------------------------------------------- adjacency

def test_adjacency_3x3_main_diagonal_exact():
    faces = grid_faces(3, 3, "main")
    a = vertex_adjacency(faces, 9)
    assert isinstance(a, sp.csr_matrix)
    assert a.shape == (9, 9) and a.dtype == bool
    dense = a.toarray()
    assert (dense == dense.T).all() and not dense.diagonal().any()
    # hand count: corners 0, 8 touch the diagonal, corners 2, 6 do not
    assert dense.sum(axis=1).tolist() == [3, 4, 2, 4, 6, 4, 2, 4, 3]
    assert np.flatnonzero(dense[4]).tolist() == [0, 1, 3, 5, 7, 8]
    assert a.nnz == 2 * 16  # 12 axis edges + 4 diagonals


def test_adjacency_3x3_other_patterns():
    anti = vertex_adjacency(grid_faces(3, 3, "anti"), 9).toarray()
    assert np.flatnonzero(anti[4]).tolist() == [1, 2, 3, 5, 6, 7]
    jack = vertex_adjacency(grid_faces(3, 3, "jack"), 9).toarray()
    assert jack[4].sum() == 8
    assert jack.sum(axis=1).tolist() == [3, 3, 3, 3, 8, 3, 3, 3, 3]


def test_adjacency_isolated_vertices_and_degenerate_faces():
    faces = np.array([[0, 1, 2], [2, 2, 3]], dtype=np.int32)
    a = vertex_adjacency(faces, 6).toarray()
    assert a.sum(axis=1).tolist() == [2, 2, 3, 1, 0, 0]
    assert not a.diagonal().any()


def test_k_ring_3x3_exact_counts():
    faces = grid_faces(3, 3, "main")
    assert k_ring(faces, 9, 1).toarray().sum(axis=1).tolist() == [3, 4, 2, 4, 6, 4, 2, 4, 3]
    r2 = k_ring(faces, 9, 2)
    assert r2.dtype == bool and not r2.diagonal().any()
    assert r2.toarray().sum(axis=1).tolist() == [8, 7, 5, 7, 8, 7, 5, 7, 8]
    # corner 2 reaches corner 6 only in 4 steps: 2 -> 1 -> 4 -> 3 -> 6
    assert k_ring(faces, 9, 3).toarray().sum(axis=1).tolist() == [8, 8, 7, 8, 8, 8, 7, 8, 8]
    assert (k_ring(faces, 9, 4).toarray().sum(axis=1) == 8).all()
    assert k_ring(faces, 9, 0).nnz == 0


@pytest.mark.parametrize("k", [1, 2, 3])
def test_k_ring_matches_graph_distance(k):
    v, faces = delaunay_mesh()
    n = len(v)
    dist = csgraph.shortest_path(vertex_adjacency(faces, n).astype(float), unweighted=True)
    expected = (dist <= k) & (dist > 0)
    got = k_ring(faces, n, k)
    assert (got.toarray() == expected).all()
    assert got.has_sorted_indices


# -------------------------------------------------------------- components

def test_connected_components_two_triangles():
    faces = np.array([[0, 1, 2], [3, 4, 5]], dtype=np.int32)
    adj = vertex_adjacency(faces, 7)
    n_comp, labels = connected_components(np.ones(7, bool), adj)
    assert n_comp == 3  # two triangles and isolated vertex 6
    assert labels[0] == labels[1] == labels[2]
    assert labels[3] == labels[4] == labels[5]
    assert len({labels[0], labels[3], labels[6]}) == 3
    mask = np.array([True, False, True, True, True, True, False])
    n_comp, labels = connected_components(mask, adj)
    assert n_comp == 2
    assert labels[1] == labels[6] == -1
    assert labels[0] == labels[2] != labels[3]
    assert set(labels[mask].tolist()) == {0, 1}


def test_connected_components_mask_splits_strip():
    # a strip of 2 x 5 vertices; removing the middle column splits it
    faces = grid_faces(5, 2)
    adj = vertex_adjacency(faces, 10)
    mask = np.ones(10, bool)
    mask[[2, 7]] = False
    n_comp, labels = connected_components(mask, adj)
    assert n_comp == 2
    assert labels[0] == labels[1] == labels[5] == labels[6]
    assert labels[3] == labels[4] == labels[8] == labels[9]
    assert labels[0] != labels[3]


def test_connected_components_empty_mask_and_weighted_adjacency():
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    adj = vertex_adjacency(faces, 3)
    n_comp, labels = connected_components(np.zeros(3, bool), adj)
    assert n_comp == 0 and (labels == -1).all()
    # explicit zeros are not edges
    w = sp.csr_matrix((np.array([1.0, 0.0, 1.0, 0.0]),
                       (np.array([0, 1, 1, 2]), np.array([1, 2, 0, 1]))), shape=(3, 3))
    n_comp, labels = connected_components(np.ones(3, bool), w)
    assert n_comp == 2 and labels[0] == labels[1] != labels[2]


# --------------------------------------------------------------- boundary

def test_boundary_vertices_grid():
    nx, ny = 5, 4
    faces = grid_faces(nx, ny)
    on = boundary_vertices(faces, nx * ny)
    grid = on.reshape(ny, nx)
    expected = np.ones((ny, nx), bool)
    expected[1:-1, 1:-1] = False
    assert (grid == expected).all()


def test_boundary_vertices_closed_and_single():
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], dtype=np.int32)
    assert not boundary_vertices(tetra, 5).any()
    assert boundary_vertices(np.array([[0, 1, 2]]), 4).tolist() == [True, True, True, False]
    # a degenerate face does not make edges boundary
    assert not boundary_vertices(np.r_[tetra, [[0, 0, 1]]], 4).any()


# ------------------------------------------------------------- morphology

def test_dilate_erode_rings_and_inverse():
    n_side = 9
    faces = grid_faces(n_side, n_side)
    n = n_side * n_side
    adj = vertex_adjacency(faces, n)
    centre = (n_side // 2) * n_side + n_side // 2
    seed = np.zeros(n, bool)
    seed[centre] = True
    for steps in (1, 2, 3):
        ball = dilate(seed, adj, steps)
        expected = k_ring(faces, n, steps)[centre].toarray().ravel()
        expected[centre] = True
        assert (ball == expected).all()
        assert (erode(ball, adj, steps) == seed).all()
    assert (dilate(seed, adj, 0) == seed).all() and (erode(seed, adj, 0) == seed).all()
    assert not erode(seed, adj, 1).any()
    # duality
    rng = np.random.default_rng(0)
    m = rng.random(n) < 0.5
    assert (erode(m, adj, 2) == ~dilate(~m, adj, 2)).all()


def test_dilate_erode_path_graph():
    # a path 0-1-2-...-9 given directly as a (weighted) adjacency matrix
    i = np.arange(9)
    adj = sp.coo_matrix((np.full(18, 2.5), (np.r_[i, i + 1], np.r_[i + 1, i])), shape=(10, 10))
    m = np.zeros(10, bool)
    m[4:6] = True
    assert np.flatnonzero(dilate(m, adj, 2)).tolist() == [2, 3, 4, 5, 6, 7]
    assert (erode(dilate(m, adj, 2), adj, 2) == m).all()
    full = np.ones(10, bool)
    assert erode(full, adj, 3).all()  # no outside: the ends do not erode


# ---------------------------------------------------------------- normals

def test_vertex_normals_flat_grid_orientation_and_offset():
    v = grid_vertices(4, 3, 0.5) + 1e3
    faces = grid_faces(4, 3)
    nrm = vertex_normals(v, faces)
    assert nrm.shape == (12, 3) and nrm.dtype == np.float64
    np.testing.assert_allclose(nrm, np.tile([0, 0, 1.0], (12, 1)), atol=1e-12)
    np.testing.assert_allclose(vertex_normals(v, faces[:, ::-1]), -nrm, atol=1e-12)


def test_vertex_normals_area_weighted():
    # two triangles sharing vertex 0: a big one in the xy plane (area 2) and
    # a small one in the xz plane (area 0.5)
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [1, 0, 0], [0, 0, 1.0]])
    faces = np.array([[0, 1, 2], [0, 4, 3]])
    nrm = vertex_normals(v, faces)
    # (v4 - v0) x (v3 - v0) = (0, 0, 1) x (1, 0, 0) = (0, 1, 0)
    expected = np.array([0.0, 1.0, 4.0]) / np.sqrt(17)  # 4 (0,0,1) + 1 (0,1,0)
    np.testing.assert_allclose(nrm[0], expected, atol=1e-15)
    np.testing.assert_allclose(nrm[1], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(nrm[3], [0, 1, 0], atol=1e-15)
    unused = vertex_normals(np.r_[v, [[5, 5, 5]]], faces)
    assert (unused[5] == 0).all()


# ------------------------------------------------------- inputs, validation

def test_inputs_not_modified():
    v, faces = delaunay_mesh()
    n = len(v)
    v_ro, f_ro = readonly(v, faces)
    rng = np.random.default_rng(3)
    mask_ro, = readonly(rng.random(n) < 0.5)
    mask_copy = mask_ro.copy()
    adj = vertex_adjacency(f_ro, n)
    # an adjacency with unsorted indices and duplicate entries must survive untouched
    coo = adj.tocoo()
    rows = np.r_[coo.row, coo.row[:5]]
    cols = np.r_[coo.col, coo.col[:5]]
    order = np.lexsort((-cols, rows))          # columns descending within rows
    rows, cols = rows[order], cols[order]
    indptr = np.r_[0, np.cumsum(np.bincount(rows, minlength=n))].astype(np.int32)
    messy = sp.csr_matrix((np.ones(cols.size, np.int8), cols.astype(np.int32), indptr),
                          shape=(n, n))
    assert not messy.has_sorted_indices
    state = (messy.data.copy(), messy.indices.copy(), messy.indptr.copy())
    k_ring(f_ro, n, 2)
    boundary_vertices(f_ro, n)
    vertex_normals(v_ro, f_ro)
    connected_components(mask_ro, messy)
    dilate(mask_ro, messy, 2)
    erode(mask_ro, messy, 2)
    assert (mask_ro == mask_copy).all()
    assert all((a == b).all() for a, b in zip(state, (messy.data, messy.indices, messy.indptr)))
    assert (v_ro == v).all() and (f_ro == faces).all()


@pytest.mark.parametrize("bad, pattern", [
    (np.zeros((5, 4), int), r"faces must be \(f, 3\) integer indices into vertices, got shape \(5, 4\)"),
    (np.zeros(6, int), r"got shape \(6,\)"),
    (np.zeros((2, 3), float), r"got dtype float64"),
    (np.array([[0, 1, 9]]), r"got indices in \[0, 9\] for 4 vertices"),
    (np.array([[0, -1, 2]]), r"got indices in \[-1, 2\] for 4 vertices"),
])
def test_invalid_faces(bad, pattern):
    for func in (vertex_adjacency, boundary_vertices):
        with pytest.raises(ValueError, match=pattern):
            func(bad, 4)
    with pytest.raises(ValueError, match=pattern):
        k_ring(bad, 4, 2)
    with pytest.raises(ValueError, match=pattern):
        vertex_normals(np.zeros((4, 3)), bad)


def test_invalid_other_arguments():
    faces = np.array([[0, 1, 2]])
    adj = vertex_adjacency(faces, 3)
    with pytest.raises(ValueError, match="k must be an integer >= 0"):
        k_ring(faces, 3, -1)
    with pytest.raises(ValueError, match="k must be an integer"):
        k_ring(faces, 3, 1.5)
    with pytest.raises(ValueError, match="n_vertices must be an integer >= 0"):
        vertex_adjacency(faces, -3)
    with pytest.raises(ValueError, match=r"mask must be an \(n,\) bool array with n = 3"):
        dilate(np.ones(4, bool), adj, 1)
    with pytest.raises(ValueError, match="mask must be an \\(n,\\) bool array, got dtype int64"):
        erode(np.ones(3, np.int64), adj, 1)
    with pytest.raises(ValueError, match="steps must be an integer >= 0"):
        dilate(np.ones(3, bool), adj, -1)
    with pytest.raises(ValueError, match="adjacency must be a scipy.sparse"):
        connected_components(np.ones(3, bool), adj.toarray())
    with pytest.raises(ValueError, match=r"adjacency must be a scipy.sparse \(n, n\) matrix, got shape \(3, 4\)"):
        connected_components(np.ones(3, bool), sp.csr_matrix((3, 4)))
    with pytest.raises(ValueError, match=r"vertices must be an \(n, 3\) float array, got shape \(3, 2\)"):
        vertex_normals(np.zeros((3, 2)), faces)
    with pytest.raises(ValueError, match="non-finite"):
        vertex_normals(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), faces)


def test_module_does_not_import_pymeshlab():
    source = pathlib.Path(topology.__file__).read_text()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            assert not any(a.name.split(".")[0] == "pymeshlab" for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert (node.module or "").split(".")[0] != "pymeshlab"

"""Mesh connectivity as sparse matrices: vertex adjacency, k-rings, connected
components of vertex masks, open-boundary vertices, graph morphology on vertex
masks, and area-weighted vertex normals.

Everything here is a pure function of numpy arrays (``vertices`` is ``(n, 3)``
float, ``faces`` is ``(f, 3)`` integer indices into ``vertices``) and returns
new arrays; inputs are never modified.  Anything that grows with the mesh is
built with ``scipy.sparse`` and vectorised numpy; the only Python loops are over
ring counts / morphology steps.

Adjacency matrices are ``scipy.sparse.csr_matrix`` of dtype ``bool`` with
``int32`` indices (when they fit), symmetric, with an empty diagonal.  Sparse
products of boolean matrices use OR/AND semantics in scipy, so path counts can
never overflow.  Functions that *accept* an adjacency matrix treat any non-zero
stored entry ``A[i, j]`` as "j is a neighbour of i".
"""
from __future__ import annotations

import operator

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from ..errors import InputError, ParameterError
from .memo import LastResult, content_key

__all__ = [
    "vertex_adjacency",
    "k_ring",
    "connected_components",
    "boundary_vertices",
    "dilate",
    "erode",
    "vertex_normals",
]


# --------------------------------------------------------------------------
# input validation (shared with planarity.py)
# --------------------------------------------------------------------------

def _check_count(name, value, minimum=0):
    """Return ``value`` as a Python int >= ``minimum`` or raise ParameterError."""
    if isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    try:
        ivalue = operator.index(value)
    except TypeError:
        raise ParameterError(
            f"{name} must be an integer >= {minimum}, got {value!r}") from None
    if ivalue < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {ivalue}")
    return ivalue


def _check_float3(values, name, n_rows=None):
    """Return ``values`` as a float64 ``(n, 3)`` array of finite values (a view
    when possible, never written to); ``n_rows`` fixes n (one row per vertex)."""
    arr = np.asarray(values)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n_rows is not None and arr.shape[0] != n_rows):
        rows = f" with n = {n_rows} (one per vertex)" if n_rows is not None else ""
        raise InputError(f"{name} must be an (n, 3) float array{rows}, got shape {arr.shape}")
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating)
                                 or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{name} must be an (n, 3) float array, got dtype {arr.dtype}")
    arr = np.asarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be an (n, 3) float array of finite values, "
                         f"got {int(np.count_nonzero(~np.isfinite(arr)))} non-finite entries")
    return arr


def _check_vertices(vertices):
    """Return ``vertices`` as a float64 ``(n, 3)`` array (a view when possible)."""
    return _check_float3(vertices, "vertices")


def _check_normals(normals, n_vertices):
    """Return ``normals`` as a float64 ``(n, 3)`` array of finite values."""
    return _check_float3(normals, "normals", n_vertices)


def _check_faces(faces, n_vertices):
    """Return ``faces`` as an integer ``(f, 3)`` array with indices in ``[0, n)``.

    The result may be a view of the input; it is never written to.
    """
    n_vertices = _check_count("n_vertices", n_vertices, 0)
    arr = np.asarray(faces)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError("faces must be (f, 3) integer indices into vertices, "
                         f"got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError("faces must be (f, 3) integer indices into vertices, "
                         f"got dtype {arr.dtype}")
    if arr.size:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= n_vertices:
            raise InputError("faces must be (f, 3) integer indices into vertices, "
                             f"got indices in [{lo}, {hi}] for {n_vertices} vertices")
    return arr


def _check_mask(mask, n_vertices, name="mask"):
    """Return ``mask`` as a bool ``(n,)`` array (a view when already bool)."""
    arr = np.asarray(mask)
    if arr.shape != (n_vertices,):
        raise InputError(f"{name} must be an (n,) bool array with n = {n_vertices} "
                         f"(one per vertex), got shape {arr.shape}")
    if arr.dtype != bool:
        raise InputError(f"{name} must be an (n,) bool array, got dtype {arr.dtype}")
    return arr


def _index_dtype(n):
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


def _structure(adjacency, name="adjacency"):
    """Boolean CSR copy of the sparsity structure of a square sparse matrix.

    Explicit zeros are dropped and duplicates merged.  The index arrays are
    copied so that nothing done to the result can touch the caller's matrix.

    Returns
    -------
    S : scipy.sparse.csr_matrix, (n, n) bool
    """
    if not sp.issparse(adjacency):
        raise InputError(f"{name} must be a scipy.sparse (n, n) matrix, "
                         f"got {type(adjacency).__name__}")
    if adjacency.ndim != 2 or adjacency.shape[0] != adjacency.shape[1]:
        raise InputError(f"{name} must be a scipy.sparse (n, n) matrix, "
                         f"got shape {adjacency.shape}")
    a = adjacency.tocsr()
    n = a.shape[0]
    s = sp.csr_matrix((np.asarray(a.data != 0, dtype=bool),
                       a.indices.copy(), a.indptr.copy()), shape=(n, n))
    s.eliminate_zeros()
    s.sum_duplicates()   # bool sum is OR; also sorts indices
    return s


def _edges(faces):
    """Directed half-edges (i -> j) of every face, as two ``(3 f,)`` arrays."""
    return faces[:, [0, 1, 2]].ravel(), faces[:, [1, 2, 0]].ravel()


# --------------------------------------------------------------------------
# connectivity
# --------------------------------------------------------------------------

def vertex_adjacency(faces, n_vertices):
    """Vertex-vertex adjacency: vertices that share a mesh edge.

    Parameters
    ----------
    faces : (f, 3) int array
        Triangle vertex indices into ``[0, n_vertices)``.
    n_vertices : int
        Number of vertices ``n`` (vertices not used by any face are isolated).

    Returns
    -------
    A : scipy.sparse.csr_matrix, (n, n) bool
        Symmetric, empty diagonal, sorted indices; ``A[i, j]`` is True iff an
        edge joins i and j.  Edges of degenerate faces (repeated indices) are
        kept, self-loops are dropped.

    Notes
    -----
    Memory is about ``5 * nnz`` bytes for the result (``nnz`` ~ 6 n on a
    closed triangle mesh) plus ~``30 f`` bytes of temporaries; the last
    result is kept (:mod:`~meshfilters.core.memo`) and a copy returned.
    """
    f = _check_faces(faces, n_vertices)
    n = int(n_vertices)
    return _LAST_ADJACENCY(content_key(f, n), lambda: _adjacency(f, n)).copy()


#: The SVM and the boundary stage ask for the same scan's adjacency (1.2 s at 2M vertices).
_LAST_ADJACENCY = LastResult()


def _adjacency(f: np.ndarray, n: int) -> sp.csr_matrix:
    """:func:`vertex_adjacency` of checked faces."""
    i, j = _edges(f)
    keep = i != j
    idt = _index_dtype(n)
    rows = np.concatenate([i[keep], j[keep]]).astype(idt, copy=False)
    cols = np.concatenate([j[keep], i[keep]]).astype(idt, copy=False)
    a = sp.coo_matrix((np.ones(rows.size, dtype=bool), (rows, cols)),
                      shape=(n, n)).tocsr()
    a.sum_duplicates()
    return a


def _identity(n):
    return sp.identity(n, dtype=bool, format="csr")


def k_ring(faces, n_vertices, k):
    """Vertices within ``k`` edges of each vertex (the k-ring neighbourhood).

    Parameters
    ----------
    faces : (f, 3) int array
        Triangle vertex indices into ``[0, n_vertices)``.
    n_vertices : int
        Number of vertices ``n``.
    k : int
        Ring count, ``k >= 0``.  ``k = 0`` gives an empty matrix, ``k = 1``
        the adjacency itself.

    Returns
    -------
    R : scipy.sparse.csr_matrix, (n, n) bool
        ``R[i, j]`` is True iff ``0 < graph distance(i, j) <= k``.  Symmetric,
        empty diagonal, sorted indices.

    Notes
    -----
    Computed as the boolean power ``(A + I)^k`` (k - 1 sparse products, whose
    boolean OR/AND arithmetic cannot overflow), then the diagonal is removed.
    On a regular mesh the result has ~``(3 k^2 + 3 k) n`` entries, i.e. ~18 n
    for k = 2: about 180 MB for 2M vertices (int32 indices + bool data); the
    peak while building it is ~400 MB and the time ~4 s (adjacency included).
    """
    k = _check_count("k", k, 0)
    a = vertex_adjacency(faces, n_vertices)
    n = a.shape[0]
    if k == 0:
        return sp.csr_matrix((n, n), dtype=bool)
    if k == 1:
        return a
    b = a + _identity(n)
    r = b
    for _ in range(k - 1):
        r = r @ b
    # every diagonal entry is stored (b contains I), so this does not change
    # the sparsity structure; eliminate_zeros then removes them.
    r.setdiag(False)
    r.eliminate_zeros()
    r.sort_indices()
    return r


def connected_components(mask, adjacency):
    """Connected components of the subgraph induced by the masked vertices.

    Parameters
    ----------
    mask : (n,) bool array
        Vertices to keep.
    adjacency : scipy.sparse matrix, (n, n)
        Any non-zero ``adjacency[i, j]`` is an edge; it is treated as
        undirected (an edge in either direction connects i and j).

    Returns
    -------
    n_components : int
        Number of components among the masked vertices (0 for an empty mask).
    labels : (n,) int64 array
        Component label in ``[0, n_components)`` for masked vertices, -1
        elsewhere.
    """
    s = _structure(adjacency)
    n = s.shape[0]
    m = _check_mask(mask, n)
    labels = np.full(n, -1, dtype=np.int64)
    idx = np.flatnonzero(m)
    if idx.size == 0:
        return 0, labels
    sub = s[idx][:, idx]
    n_comp, lab = csgraph.connected_components(sub, directed=False)
    labels[idx] = lab
    return int(n_comp), labels


def components_touching(label: np.ndarray, region: np.ndarray, adjacency) -> np.ndarray:
    """The mesh-connected components of ``label`` that share a vertex with ``region``."""
    n_comp, comp = connected_components(label, adjacency)
    if n_comp == 0:
        return label.copy()
    hit = np.zeros(n_comp, dtype=bool)
    hit[np.unique(comp[label & region])] = True
    return label & (comp >= 0) & hit[np.maximum(comp, 0)]


def boundary_vertices(faces, n_vertices):
    """Vertices on open boundary edges (edges used by exactly one face).

    Parameters
    ----------
    faces : (f, 3) int array
        Triangle vertex indices into ``[0, n_vertices)``.
    n_vertices : int
        Number of vertices ``n``.

    Returns
    -------
    on_boundary : (n,) bool array
        True for endpoints of edges that belong to exactly one face.  Edges
        shared by 3 or more faces (non-manifold) are not boundary.  Faces with
        repeated vertex indices are ignored.  Isolated vertices are False.
    """
    f = _check_faces(faces, n_vertices)
    n = int(n_vertices)
    good = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    i, j = _edges(f[good])
    idt = _index_dtype(n)
    lo = np.minimum(i, j).astype(idt, copy=False)
    hi = np.maximum(i, j).astype(idt, copy=False)
    counts = sp.coo_matrix((np.ones(lo.size, dtype=np.int32), (lo, hi)),
                           shape=(n, n)).tocsr()   # sums duplicates: edge use counts
    counts = counts.tocoo()
    single = counts.data == 1
    out = np.zeros(n, dtype=bool)
    out[counts.row[single]] = True
    out[counts.col[single]] = True
    return out


# --------------------------------------------------------------------------
# morphology
# --------------------------------------------------------------------------

def _grow(mask, s, steps):
    out = mask.copy()
    for _ in range(steps):
        new = out | (s @ out)
        if np.array_equal(new, out):
            break
        out = new
    return out


def dilate(mask, adjacency, steps=1):
    """Grow a vertex mask by ``steps`` rings.

    Parameters
    ----------
    mask : (n,) bool array
    adjacency : scipy.sparse matrix, (n, n)
        Non-zero ``adjacency[i, j]`` means j is a neighbour of i (normally the
        symmetric output of :func:`vertex_adjacency`).
    steps : int, optional
        Number of rings, ``>= 0`` (0 returns a copy).

    Returns
    -------
    dilated : (n,) bool array
        True where the graph distance to a True vertex of ``mask`` is at most
        ``steps``.
    """
    s = _structure(adjacency)
    m = _check_mask(mask, s.shape[0])
    steps = _check_count("steps", steps, 0)
    return _grow(m, s, steps)


def erode(mask, adjacency, steps=1):
    """Shrink a vertex mask by ``steps`` rings (the dual of :func:`dilate`).

    Parameters
    ----------
    mask : (n,) bool array
    adjacency : scipy.sparse matrix, (n, n)
        Non-zero ``adjacency[i, j]`` means j is a neighbour of i.
    steps : int, optional
        Number of rings, ``>= 0`` (0 returns a copy).

    Returns
    -------
    eroded : (n,) bool array
        True where every vertex within ``steps`` edges is True in ``mask``,
        i.e. ``~dilate(~mask, adjacency, steps)``.  The mesh boundary does not
        erode anything by itself (there is no "outside" vertex).
    """
    s = _structure(adjacency)
    m = _check_mask(mask, s.shape[0])
    steps = _check_count("steps", steps, 0)
    return ~_grow(~m, s, steps)


# --------------------------------------------------------------------------
# normals
# --------------------------------------------------------------------------

def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(f, 3) ``(v1 - v0) x (v2 - v0)`` of each triangle: twice its area
    times its unit normal, oriented by the winding."""
    v0 = vertices[faces[:, 0]]
    return np.cross(vertices[faces[:, 1]] - v0, vertices[faces[:, 2]] - v0)


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (f, 3) int array
        Triangle vertex indices; orientation (counter-clockwise seen from the
        front) defines the normal direction.

    Returns
    -------
    normals : (n, 3) float64 array
        Sum over incident faces of ``(v1 - v0) x (v2 - v0)`` (twice the area
        times the unit face normal), normalised to unit length.  Vertices with
        no (non-degenerate) incident face, or whose contributions cancel, get
        ``(0, 0, 0)``.
    """
    v = _check_vertices(vertices)
    f = _check_faces(faces, v.shape[0])
    n = v.shape[0]
    fn = face_cross(v, f)      # (f, 3)
    idx = f.ravel()
    acc = np.empty((n, 3), dtype=np.float64)
    for c in range(3):
        acc[:, c] = np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=n)
    length = np.linalg.norm(acc, axis=1)
    ok = length > 0
    acc[ok] /= length[ok, None]
    acc[~ok] = 0.0
    return acc

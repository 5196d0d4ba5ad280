"""Planarity l_i of the paper (Sec. 4.2): "the signed distance between the point
and the average plane fitted to its 2-ring neighbours".

For every vertex i with neighbour set N(i) (i itself excluded) the least-squares
plane of the points ``{p_j : j in N(i)}`` passes through their centroid ``c_i``
and has as normal ``m_i`` the eigenvector of the smallest eigenvalue of their
covariance.  ``m_i`` is oriented to agree with the vertex normal ``n_i``
(``m_i . n_i >= 0``), and::

    l_i = (p_i - c_i) . m_i

so ``l_i > 0`` when the vertex sticks out along its normal (a convex bump, the
top edge of a relief step) and ``l_i < 0`` in a concavity (the foot of a step).

Neighbourhoods
--------------
:func:`planarity`        k-ring neighbours (the paper uses k = 2); resolution
                         dependent.
:func:`planarity_radius` all vertices within a metric ``radius`` of p_i; the
                         scale is chosen in mesh units (e.g. 1 mm sees a
                         0.3-0.5 mm step whatever the sampling density).
:func:`planarity_from_neighbours`  any neighbourhood given as a sparse matrix.
:func:`planarity_reference`  slow per-vertex oracle for the tests.

Conventions
-----------
* Vertices with fewer than 3 neighbours get 0.
* Vertices whose normal is the zero vector (no orientation) get 0.
* When the neighbours do not define a unique plane (collinear or coincident
  points: the two, or three, smallest covariance eigenvalues equal to within
  ``1e-8`` of the largest), the plane is chosen among the admissible ones as
  the one whose normal is closest to the vertex normal.
* Only the sign of a given normal is used; normals need not be unit length.

Vectorisation and precision
---------------------------
With ``R`` the boolean (n, n) neighbour matrix and ``q = p - mean(p)`` the
globally centred coordinates, the counts, first and second moments of every
neighbourhood come from one sparse product ``R @ [q, q q^T]`` ((n, 9) result);
the (n, 3, 3) covariances are then diagonalised by one batched
``numpy.linalg.eigh``.  Centring removes the scanner's coordinate offset (1e3 mm
offsets are harmless); the remaining cancellation in ``E[q q^T] - c c^T`` is
about ``eps * (L / s)^2`` relative, with L the mesh extent and s the
neighbourhood size (~1e-11 for a 200 mm scan and 1 mm neighbourhoods).
"""
from __future__ import annotations

import numbers
from collections import deque

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import ParameterError
from .topology import (
    _check_count,
    _check_faces,
    _check_normals,
    _check_vertices,
    _index_dtype,
    _structure,
    k_ring,
    vertex_normals,
)

__all__ = [
    "planarity",
    "planarity_radius",
    "planarity_from_neighbours",
    "neighbour_planes",
    "radius_neighbours",
    "planarity_reference",
]

#: relative eigenvalue gap below which the LSQ plane is considered not unique
DEGENERATE_TOL = 1e-8

_MIN_NEIGHBOURS = 3


def _check_radius(radius):
    if isinstance(radius, (bool, np.bool_)) or not isinstance(radius, numbers.Real):
        raise ParameterError(f"radius must be a positive finite number, got {radius!r}")
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise ParameterError(f"radius must be a positive finite number, got {r!r}")
    return r


# --------------------------------------------------------------------------
# vectorised core
# --------------------------------------------------------------------------

def _select_normals(w, e, normals):
    """Plane normals from ascending eigen-decompositions, oriented by ``normals``.

    Parameters
    ----------
    w : (m, 3) ascending eigenvalues
    e : (m, 3, 3) eigenvectors, ``e[:, :, k]`` belongs to ``w[:, k]``
    normals : (m, 3) vertex normals (any length)

    Returns
    -------
    plane_normals : (m, 3) unit vectors with ``plane_normals . normals >= 0``
    """
    m_vec = e[:, :, 0].copy()
    scale = w[:, 2]
    deg1 = (w[:, 1] - w[:, 0]) <= DEGENERATE_TOL * scale     # collinear (or worse)
    deg2 = (w[:, 2] - w[:, 0]) <= DEGENERATE_TOL * scale     # all points coincide
    if np.any(deg1):
        e0, e1 = e[deg1, :, 0], e[deg1, :, 1]
        nd = normals[deg1]
        proj = (np.einsum("ij,ij->i", nd, e0)[:, None] * e0
                + np.einsum("ij,ij->i", nd, e1)[:, None] * e1)
        proj[deg2[deg1]] = nd[deg2[deg1]]
        length = np.linalg.norm(proj, axis=1)
        ok = length > 0
        sub = m_vec[deg1]
        sub[ok] = proj[ok] / length[ok, None]
        m_vec[deg1] = sub
    dots = np.einsum("ij,ij->i", m_vec, normals)
    m_vec[dots < 0] *= -1.0
    return m_vec


def _neighbour_matrix(neighbours, n):
    """Canonical boolean CSR neighbour matrix with the diagonal removed."""
    s = _structure(neighbours, name="neighbours")
    if s.shape[0] != n:
        raise ParameterError(f"neighbours must be a scipy.sparse (n, n) matrix with "
                             f"n = {n} (one row per vertex), got shape {s.shape}")
    rows = np.repeat(np.arange(n, dtype=s.indices.dtype), np.diff(s.indptr))
    off = s.indices != rows
    if not np.all(off):
        s = sp.csr_matrix((s.data[off], (rows[off], s.indices[off])), shape=(n, n))
        s.sum_duplicates()
    return s


def _planes_csr(v, normals, r):
    """Core: v (n, 3), normals (n, 3), r canonical bool CSR without diagonal.

    Returns (q, centroid, plane normal, spread, valid): the globally centred
    points (n, 3), and for the ``valid`` rows (at least 3 neighbours and a
    non-zero normal) their neighbours' centroid (m, 3) in the same coordinates,
    the unit plane normal (m, 3) oriented by ``normals`` and the RMS distance
    (m,) of the neighbours from their plane.
    """
    n = v.shape[0]
    counts = np.diff(r.indptr)
    q = v - v.mean(axis=0) if n else v
    valid = (counts >= _MIN_NEIGHBOURS) & np.any(normals != 0, axis=1)
    if not np.any(valid):
        return q, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), valid
    x = np.empty((n, 9), dtype=np.float64)
    x[:, :3] = q
    x[:, 3] = q[:, 0] * q[:, 0]
    x[:, 4] = q[:, 1] * q[:, 1]
    x[:, 5] = q[:, 2] * q[:, 2]
    x[:, 6] = q[:, 0] * q[:, 1]
    x[:, 7] = q[:, 0] * q[:, 2]
    x[:, 8] = q[:, 1] * q[:, 2]
    sums = r @ x                                          # (n, 9)
    c = counts[valid].astype(np.float64)[:, None]
    mom = sums[valid] / c
    centroid = mom[:, :3]
    cov = np.empty((mom.shape[0], 3, 3), dtype=np.float64)
    cov[:, 0, 0] = mom[:, 3] - centroid[:, 0] * centroid[:, 0]
    cov[:, 1, 1] = mom[:, 4] - centroid[:, 1] * centroid[:, 1]
    cov[:, 2, 2] = mom[:, 5] - centroid[:, 2] * centroid[:, 2]
    cov[:, 0, 1] = cov[:, 1, 0] = mom[:, 6] - centroid[:, 0] * centroid[:, 1]
    cov[:, 0, 2] = cov[:, 2, 0] = mom[:, 7] - centroid[:, 0] * centroid[:, 2]
    cov[:, 1, 2] = cov[:, 2, 1] = mom[:, 8] - centroid[:, 1] * centroid[:, 2]
    w, e = np.linalg.eigh(cov)
    return q, centroid, _select_normals(w, e, normals[valid]), np.sqrt(np.maximum(w[:, 0], 0.0)), valid


def _planarity_csr(v, normals, r):
    """Core of the planarity: v (n, 3), normals (n, 3), r as :func:`_planes_csr`."""
    q, centroid, plane_n, _, valid = _planes_csr(v, normals, r)
    out = np.zeros(v.shape[0], dtype=np.float64)
    out[valid] = np.einsum("ij,ij->i", q[valid] - centroid, plane_n)
    return out


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------

def planarity_from_neighbours(vertices, normals, neighbours):
    """Planarity over arbitrary neighbourhoods given as a sparse matrix.

    Parameters
    ----------
    vertices : (n, 3) float array
    normals : (n, 3) float array
        Orientation reference per vertex (only the sign of the dot product
        with the plane normal is used).
    neighbours : scipy.sparse matrix, (n, n)
        Non-zero ``neighbours[i, j]`` puts p_j in the neighbourhood of i
        (diagonal entries are ignored; weights are not used).

    Returns
    -------
    l : (n,) float64 array
        Signed distance of p_i to the LSQ plane of its neighbours.

    Notes
    -----
    Memory: the canonicalised neighbour matrix (~5 bytes per stored entry),
    a float64 copy of its data inside the sparse product (8 bytes per entry),
    plus ~200 bytes per vertex.
    """
    v = _check_vertices(vertices)
    n = v.shape[0]
    nrm = _check_normals(normals, n)
    r = _neighbour_matrix(neighbours, n)
    return _planarity_csr(v, nrm, r)


def neighbour_planes(vertices, normals, neighbours):
    """The least-squares plane of each vertex's neighbours (the vertex excluded).

    Parameters as :func:`planarity_from_neighbours`.

    Returns
    -------
    centroid : (n, 3) float64 array
        The neighbours' centroid (zeros where ``valid`` is False).
    normal : (n, 3) float64 array
        The plane's unit normal, oriented by ``normals`` (zeros where not valid).
    spread : (n,) float64 array
        The RMS distance of the neighbours from their plane (0 where not valid).
    valid : (n,) bool array
        At least 3 neighbours and a non-zero normal.
    """
    v = _check_vertices(vertices)
    n = v.shape[0]
    q, c, m, rms, valid = _planes_csr(v, _check_normals(normals, n), _neighbour_matrix(neighbours, n))
    centroid, normal, spread = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    centroid[valid] = c + (v.mean(axis=0) if n else 0.0)
    normal[valid], spread[valid] = m, rms
    return centroid, normal, spread, valid


def planarity(vertices, faces, normals=None, rings=2):
    """The paper's planarity: signed distance to the LSQ plane of the k-ring.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (f, 3) int array
        Triangle vertex indices into ``vertices``.
    normals : (n, 3) float array, optional
        Vertex normals used to orient the plane normal; default the
        area-weighted normals of :func:`meshfilters.core.topology.vertex_normals`.
    rings : int, optional
        Ring count k >= 1 of the neighbourhood (the vertex itself excluded);
        the paper uses 2.

    Returns
    -------
    l : (n,) float64 array
        ``(p_i - c_i) . m_i`` (see the module docstring); 0 for vertices with
        fewer than 3 neighbours or a zero normal.

    Notes
    -----
    Cost is dominated by :func:`~meshfilters.core.topology.k_ring` (for
    rings=2, ~18 n stored entries, ~13 bytes each during the moment product)
    and a batched 3x3 ``eigh``: ~0.4 s and ~50 MB for 150k vertices.
    """
    v = _check_vertices(vertices)
    n = v.shape[0]
    f = _check_faces(faces, n)
    rings = _check_count("rings", rings, 1)
    nrm = vertex_normals(v, f) if normals is None else _check_normals(normals, n)
    r = k_ring(f, n, rings)
    return _planarity_csr(v, nrm, r)


def radius_neighbours(vertices, radius):
    """Metric neighbourhoods: all other vertices within ``radius``.

    Parameters
    ----------
    vertices : (n, 3) float array
    radius : float
        Positive search radius in mesh units (inclusive: ``|p_j - p_i| <= radius``).

    Returns
    -------
    R : scipy.sparse.csr_matrix, (n, n) bool
        Symmetric, empty diagonal (coincident duplicate vertices *are*
        neighbours of each other), sorted indices.

    Notes
    -----
    Uses ``cKDTree.query_pairs``; with ``k`` neighbours per vertex on average
    the peak memory is ~``16 k n`` bytes (the pair list and the COO
    temporaries), the result ~``5 k n`` bytes.  On a 0.3 mm sampling a 1 mm
    radius gives k ~ 35, i.e. ~85-100 MB peak for 150k vertices.  Note that a
    metric ball can reach across thin walls to the other side of a surface.
    """
    v = _check_vertices(vertices)
    r = _check_radius(radius)
    n = v.shape[0]
    idt = _index_dtype(n)
    if n == 0:
        return sp.csr_matrix((0, 0), dtype=bool)
    tree = cKDTree(v - v.mean(axis=0))
    pairs = tree.query_pairs(r, output_type="ndarray").astype(idt, copy=False)
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    del pairs
    out = sp.coo_matrix((np.ones(rows.size, dtype=bool), (rows, cols)),
                        shape=(n, n)).tocsr()
    out.sum_duplicates()
    return out


def planarity_radius(vertices, normals, radius, neighbours=None):
    """Planarity over a metric neighbourhood of radius ``radius``.

    The same signed distance as :func:`planarity`, but the plane is fitted to
    all vertices within ``radius`` of p_i (p_i excluded), so the scale is set
    in mesh units: e.g. ``radius = 1.0`` mm responds to a 0.3-0.5 mm relief
    step while the plane estimate averages out ~0.08 mm scanner noise.  (The
    vertex's own noise is not averaged: on a noisy plane ``std(l)`` is about
    the noise level whatever the radius.)

    Parameters
    ----------
    vertices : (n, 3) float array
    normals : (n, 3) float array
        Orientation reference per vertex (e.g. from
        :func:`~meshfilters.core.topology.vertex_normals`).
    radius : float
        Positive neighbourhood radius in mesh units (inclusive).
    neighbours : scipy.sparse matrix, (n, n), optional
        Precomputed neighbourhoods, e.g. ``radius_neighbours(vertices, radius)``
        kept to evaluate several normal fields; when given, no search is done
        and ``radius`` is only validated.

    Returns
    -------
    l : (n,) float64 array
        Signed distance of p_i to the LSQ plane of its radius neighbours; 0
        for vertices with fewer than 3 neighbours or a zero normal.

    Notes
    -----
    Time and memory scale with the total neighbour count ``k n``: see
    :func:`radius_neighbours`: ~0.7-0.9 s and ~100 MB peak for 150k vertices at
    0.3 mm spacing with radius 1 mm (k ~ 35).  For a sharp step the ball must
    be larger than the wall height to reach across it.
    """
    v = _check_vertices(vertices)
    n = v.shape[0]
    nrm = _check_normals(normals, n)
    r_val = _check_radius(radius)
    if neighbours is None:
        r = radius_neighbours(v, r_val)
    else:
        r = _neighbour_matrix(neighbours, n)
    return _planarity_csr(v, nrm, r)


# --------------------------------------------------------------------------
# slow oracle
# --------------------------------------------------------------------------

def planarity_reference(vertices, faces, normals=None, rings=2, *, radius=None):
    """Slow, obvious per-vertex planarity, used as the oracle in the tests.

    Breadth-first k-rings over Python adjacency sets (or brute-force metric
    balls when ``radius`` is given), then one SVD per vertex.  Same
    conventions as :func:`planarity` (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (f, 3) int array
    normals : (n, 3) float array, optional
        Default: area-weighted vertex normals, accumulated face by face.
    rings : int, optional
        Ring count k >= 1 (ignored when ``radius`` is given).
    radius : float, optional
        Use all vertices within this distance instead of k-rings.

    Returns
    -------
    l : (n,) float64 array
    """
    v = _check_vertices(vertices)
    n = v.shape[0]
    f = _check_faces(faces, n)
    rings = _check_count("rings", rings, 1)
    if radius is not None:
        radius = _check_radius(radius)

    if normals is None:
        nrm = np.zeros((n, 3))
        for a, b, c in f:
            face_normal = np.cross(v[b] - v[a], v[c] - v[a])
            for idx in (a, b, c):
                nrm[idx] += face_normal
        for i in range(n):
            length = np.linalg.norm(nrm[i])
            nrm[i] = nrm[i] / length if length > 0 else 0.0
    else:
        nrm = _check_normals(normals, n)

    adjacent = [set() for _ in range(n)]
    for face in f:
        for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
            if a != b:
                adjacent[a].add(int(b))
                adjacent[b].add(int(a))

    out = np.zeros(n)
    for i in range(n):
        if radius is None:
            dist = {i: 0}
            queue = deque([i])
            while queue:
                u = queue.popleft()
                if dist[u] == rings:
                    continue
                for w_ in adjacent[u]:
                    if w_ not in dist:
                        dist[w_] = dist[u] + 1
                        queue.append(w_)
            nbrs = sorted(j for j in dist if j != i)
        else:
            d = np.sqrt(((v - v[i]) ** 2).sum(axis=1))
            nbrs = [j for j in np.flatnonzero(d <= radius) if j != i]
        if len(nbrs) < _MIN_NEIGHBOURS or not np.any(nrm[i] != 0):
            continue
        pts = v[nbrs]
        centroid = pts.mean(axis=0)
        _, sing, vt = np.linalg.svd(pts - centroid, full_matrices=True)
        lam = np.zeros(3)
        lam[:sing.size] = sing ** 2 / len(nbrs)
        # ascending order of covariance eigenvalues / eigenvectors
        lam = lam[::-1]
        vecs = vt[::-1]
        normal = vecs[0]
        if lam[1] - lam[0] <= DEGENERATE_TOL * lam[2]:
            if lam[2] - lam[0] <= DEGENERATE_TOL * lam[2]:
                proj = nrm[i].copy()
            else:
                proj = (nrm[i] @ vecs[0]) * vecs[0] + (nrm[i] @ vecs[1]) * vecs[1]
            if np.linalg.norm(proj) > 0:
                normal = proj / np.linalg.norm(proj)
        if normal @ nrm[i] < 0:
            normal = -normal
        out[i] = (v[i] - centroid) @ normal
    return out

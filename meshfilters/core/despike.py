"""Spikes: single vertices a scanner threw off the surface, put back onto it.

A scanner's outliers (a specular glint, a pixel of a depth map with a wrong
count, a stray point that the meshing joined in) are single vertices far off
the surface their neighbours agree on.  The coarse segmentation, the depth
scale and the SVM's features all see them: a 40k coin height map with 0.1 %
of its vertices thrown 2 mm along their normals lost 0.90 of its IoU
(``benchmarks/bench_spikes.py --along vertex_normal``).

A vertex i with at least :data:`MIN_RING` neighbours is a spike when it
stands out from them in three ways a resolved surface cannot, each by
``threshold`` times the larger of the scan's noise sigma and the ring's own
spread (the RMS distance of the neighbours from their plane: a ring across a
step's foot or a shoulder is no plane to stand out from):

* beyond *every* neighbour: ``(p_i - p_j) . m_i`` has one sign for each
  neighbour j, where ``m_i`` is the normal of the neighbours' least-squares
  plane (:func:`~meshfilters.core.planarity.neighbour_planes`, the vertex
  itself excluded).  A ridge, a step's top edge or a one-vertex-wide line
  has neighbours along it at its own height;
* off the ring's plane: the 1-ring planarity ``l_i``;
* beyond its neighbours' own planarity: ``l_i - mean_j l_j``.  On a smooth cap
  every vertex stands over its ring by the curvature, so its neighbours do
  too; a spike pulls their planes towards it and their planarity has the
  other sign;

and when its outer ring (the vertices two edges away) goes on in the ring's
plane, to within 1 / ``threshold`` of ``l_i`` in the median
(:func:`_outer_spread`): four or five neighbours split between a step's foot
and its top fit a chord plane the surface beyond them leaves.

Two spikes side by side are not beyond one another; a pair is read by the
same tests on each one's ring without the other (its *partner*: the
neighbour whose own planarity stands farthest out on its side -- a pair pulls
every other neighbour's plane, whose planarity takes the other sign), when
the two are each other's partners and each stands beyond the other's
reduced ring too.  Three or more together stay (a cluster of outliers is a
small relief for the segmentation to judge).  A feature narrower than the
sampling in every direction -- a cone's tip a single vertex wide -- passes
the tests and is cut back to its ring, as by any outlier filter: the scan
does not resolve it.

The noise sigma is the robust sigma of the 1-ring planarity over the scan,
no less than :data:`RESOLUTION` of the median edge length (a noise-free
synthetic scan).  A spike is moved to its neighbours' centroid, on their plane
and inside their ring whatever the units (in a depth map's pixels and counts
a ring's plane is steep, and a projection onto it along its normal threw a
2 mm pit across the scan: a coin's IoU 0.98 -> 0.82); on a grid's
triangulation the centroid is the vertex's own pixel (a pair's spikes go to
their reduced rings' centroids).  :func:`repaired_normals` recomputes the
normals round the moved vertices and keeps every other.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError
from .planarity import neighbour_planes
from .robust import MAD_TO_SIGMA, robust_sigma
from .topology import _check_float3, vertex_adjacency, vertex_normals

#: A spike stands out from every neighbour by this many noise sigmas: with
#: each neighbour's difference a 6-sigma event for Gaussian noise, no vertex of
#: a clean scan of millions is taken, and real outliers (glints, bad depth
#: counts) stand tens to hundreds of sigmas out.
SPIKE_SIGMAS = 8.0

#: The noise sigma is at least this share of the median edge length: heights
#: resolved to 1 % of the sampling step are finer than any scanner's noise, and
#: a noise-free scan's curvature is not read as spikes.
RESOLUTION = 0.01


#: Neighbours a vertex needs to be judged: three fit a plane exactly, so their
#: spread about it says nothing of the surface (a disc's border corners).
MIN_RING = 4


@dataclass(frozen=True)
class SpikeRepair:
    """spike : (n,) bool the vertices moved;  position : (k, 3) their new
    positions (their neighbours' centroids), in ``spike``'s order;  sigma : the
    noise sigma the test used;  threshold : in noise sigmas."""

    spike: np.ndarray
    position: np.ndarray
    sigma: float
    threshold: float

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.spike))

    def applied(self, points: np.ndarray) -> np.ndarray:
        """A copy of ``points`` (n, 3) with the spikes moved."""
        out = np.array(points, dtype=np.float64)
        out[self.spike] = self.position
        return out


def find_spikes(points: np.ndarray, faces: np.ndarray, threshold: float = SPIKE_SIGMAS) -> SpikeRepair:
    """The spike vertices of a triangle mesh and where they belong.

    points : (n, 3) float;  faces : (f, 3) int;  threshold : noise sigmas a
    spike stands out from its ring (see the module docstring).
    """
    if isinstance(threshold, (bool, np.bool_)) or not (isinstance(threshold, numbers.Real) and np.isfinite(threshold)
                                                       and threshold > 0):
        raise ParameterError(f"find_spikes: threshold must be a positive number of noise sigmas, got {threshold!r}")
    P = np.ascontiguousarray(_check_float3(points, "points"))  # one memory order, one rounding (a MeshSet's is F)
    A = vertex_adjacency(faces, P.shape[0])
    N = vertex_normals(P, faces)  # the orientation only signs the planarity; the tests are symmetric
    ring = _Ring.of(P, A, N)
    sigma = max(robust_sigma(ring.l[ring.valid]) if ring.valid.any() else 0.0, RESOLUTION * _median_edge(P, A))
    single = ring.stands_out(P, sigma, threshold)
    single &= ring.side * (ring.l - _row_means(A, ring.l)) > ring.cut(sigma, threshold)
    single = _outer_agrees(P, A, ring, single, threshold)
    A1, partner = _without_partner(A, ring, threshold * sigma, single)
    paired = _Ring.of(P, A1, N)
    pair = _outer_agrees(P, A, paired, _pairs(P, paired, partner, sigma, threshold), threshold)
    spike = single | pair
    position = np.where(single[:, None], ring.centroid, paired.centroid)[spike]
    return SpikeRepair(spike, position, float(sigma), float(threshold))


@dataclass(frozen=True)
class _Ring:
    """Each vertex's neighbours' plane (:func:`neighbour_planes`) and the
    vertex's signed distance ``l`` from it; ``A`` the neighbourhoods."""

    A: object
    centroid: np.ndarray
    m: np.ndarray
    spread: np.ndarray
    valid: np.ndarray
    l: np.ndarray

    @classmethod
    def of(cls, P: np.ndarray, A, N: np.ndarray) -> "_Ring":
        centroid, m, spread, valid = neighbour_planes(P, N, A)
        valid &= np.diff(A.indptr) >= MIN_RING
        return cls(A, centroid, m, spread, valid, np.where(valid, np.einsum("ij,ij->i", P - centroid, m), 0.0))

    @property
    def side(self) -> np.ndarray:
        return np.sign(self.l)

    def cut(self, sigma: float, threshold: float) -> np.ndarray:
        """How far a spike stands out: ``threshold`` x the larger of ``sigma``
        and the ring's spread."""
        return threshold * np.maximum(sigma, self.spread)

    def stands_out(self, P: np.ndarray, sigma: float, threshold: float) -> np.ndarray:
        """Off the plane and beyond every neighbour, by :meth:`cut`."""
        cut = self.cut(sigma, threshold)
        return self.valid & (self.side * self.l > cut) & _beyond_ring(P, self.A, self.m, self.side, cut)


def _without_partner(A, ring: _Ring, cut: float, single: np.ndarray):
    """Each vertex's partner -- the neighbour whose own planarity stands
    farthest out on the vertex's side, by more than ``cut``, and no single
    spike (the other spike of a pair: the pair pulls every other neighbour's
    plane, whose planarity takes the other sign) -- or -1, and the rings of
    the vertices that stand out by ``cut`` themselves and have one, without
    it (a CSR matrix whose other rows are empty: only those can be a pair's)."""
    n = A.shape[0]
    rows = _row_index(A)
    own = ring.valid & ~single & (ring.side * ring.l > cut)
    at = own[rows] & ~single[A.indices]
    out = ring.side[rows[at]] * ring.l[A.indices[at]]
    rows_at, cols_at = rows[at], A.indices[at]
    order = np.lexsort((-out, rows_at))
    first_of_row = np.ones(order.size, dtype=bool)
    first_of_row[1:] = rows_at[order[1:]] != rows_at[order[:-1]]
    first = order[first_of_row]
    first = first[out[first] > cut]
    partner = np.full(n, -1)
    partner[rows_at[first]] = cols_at[first]
    has = partner >= 0
    keep = has[rows] & (A.indices != partner[rows])
    A1 = sp.csr_matrix((np.ones(int(keep.sum()), dtype=bool), (rows[keep], A.indices[keep])), shape=A.shape)
    return A1, partner


def _pairs(P: np.ndarray, ring: _Ring, partner: np.ndarray, sigma: float, threshold: float) -> np.ndarray:
    """Two neighbouring spikes: each, partners of each other, stands out of
    its ring without the other (``ring``), and the other stands beyond that
    ring's plane on the same side by as much."""
    cut = ring.cut(sigma, threshold)
    out = ring.stands_out(P, sigma, threshold) & (partner >= 0)
    j = np.where(out, partner, 0)
    mutual = out & out[j] & (partner[j] == np.arange(P.shape[0])) & (ring.side[j] == ring.side)
    return mutual & (ring.side * np.einsum("ij,ij->i", P[j] - ring.centroid, ring.m) > cut)


def _outer_agrees(P: np.ndarray, A, ring: _Ring, mask: np.ndarray, threshold: float) -> np.ndarray:
    """``mask`` where the outer ring goes on in the vertex's ring's plane, to
    within 1 / ``threshold`` of the vertex's distance from it."""
    idx = np.flatnonzero(mask)
    out = mask.copy()
    out[idx] = np.abs(ring.l[idx]) > threshold * _outer_spread(P, A, idx, ring.centroid[idx], ring.m[idx])
    return out


def repaired_normals(points: np.ndarray, faces: np.ndarray, normals: np.ndarray, spike: np.ndarray) -> np.ndarray:
    """``normals`` (n, 3) with those of the moved vertices ``spike`` and of
    their neighbours recomputed (area-weighted) from the repaired ``points``;
    every other vertex keeps its own (a scan's normals as given)."""
    A = vertex_adjacency(faces, len(points))
    near = spike | (A @ spike.astype(np.int32) > 0)
    out = np.array(normals, dtype=np.float64)
    out[near] = vertex_normals(points, faces)[near]
    return out


def _beyond_ring(P: np.ndarray, A, m: np.ndarray, side: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """Per vertex, whether it stands beyond every neighbour, by ``cut`` along
    its ring's normal ``m`` on its ``side``."""
    rows = _row_index(A)
    beyond = side[rows] * np.einsum("ij,ij->i", P[rows] - P[A.indices], m[rows]) > cut[rows]
    return np.bincount(rows[~beyond], minlength=P.shape[0]) == 0


def _outer_spread(P: np.ndarray, A, idx: np.ndarray, centroid: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The robust spread (1.4826 x the median distance) of the outer rings of
    the vertices ``idx`` (the vertices two edges away) about their 1-ring's
    planes (``centroid``, ``m``, one row per vertex): the surface round a
    spike goes on in its ring's plane, to within the scan's noise there,
    where a ring cut across a step's foot fits a plane the surface leaves
    (and a few other spikes among the outer ring do not move a median)."""
    if idx.size == 0:
        return np.zeros(0)
    near = A[idx].astype(np.int32)
    paths = (near @ A.astype(np.int32)).tocsr()
    outer = (paths - paths.multiply(near)).tocsr()  # drop the 1-ring (near holds ones)
    outer.eliminate_zeros()
    rows = _row_index(outer)
    cols = outer.indices
    keep = cols != idx[rows]
    rows, cols = rows[keep], cols[keep]
    d = np.abs(np.einsum("ij,ij->i", P[cols] - centroid[rows], m[rows]))
    d = d[np.lexsort((d, rows))]
    counts = np.bincount(rows, minlength=idx.size)
    starts = np.cumsum(counts) - counts
    spread = np.full(idx.size, np.inf)  # no outer ring (a lone fan): nothing to judge by
    has = counts > 0
    spread[has] = MAD_TO_SIGMA * d[starts[has] + (counts[has] - 1) // 2]
    return spread


def _row_index(A) -> np.ndarray:
    """The row of each stored entry of the CSR matrix ``A``, in storage order."""
    return np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))


def _median_edge(P: np.ndarray, A) -> float:
    """The median length of the mesh's edges (0 without edges)."""
    upper = A.tocoo()
    keep = upper.row < upper.col
    if not keep.any():
        return 0.0
    return float(np.median(np.linalg.norm(P[upper.row[keep]] - P[upper.col[keep]], axis=1)))


def _row_means(A, values: np.ndarray) -> np.ndarray:
    """The mean of ``values`` over each vertex's neighbours (0 where none)."""
    counts = np.diff(A.indptr)
    sums = A.astype(np.float64) @ values
    return np.divide(sums, counts, out=np.zeros_like(sums), where=counts > 0)

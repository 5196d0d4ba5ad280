"""Tensor-product B-spline surfaces with open uniform knots: basis, sparse design
matrix, exact tension (smoothness) matrices, penalised least-squares fit,
evaluation with derivatives, and vectorised foot-point projection.

The fit minimises (paper Eq. 2)::

    sum_i w_i |S(u_i, v_i) - p_i|^2  +  gamma * T(S)

over the control points of ``S(u, v) = sum_jk s_jk N_j(u) N_k(v)`` on the
parameter domain ``[0, 1]^2``, where the tension ``T`` is one of

``thin_plate``   int S_uu^2 + 2 S_uv^2 + S_vv^2           (the paper's term)
``membrane``     int S_u^2 + S_v^2
``third``        int S_uuu^2 + 3 S_uuv^2 + 3 S_uvv^2 + S_vvv^2

Because u, v live in [0, 1] and S is in mesh units, ``T`` has units of
mesh-units^2 like the data term; gamma is therefore a pure number, but its
effect grows with the parameter-domain size in mesh units (a derivative with
respect to u is a derivative with respect to length times the rectangle's
side) and shrinks with the number of points m.  The paper's gamma = 1e-3 was
tuned for ~60k points over a rectangle a few centimetres across.

"degree" is the polynomial degree (3 = cubic), never "order".
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from ..errors import FitError
from .threads import each_chunk, one_blas_thread

TENSIONS = ("thin_plate", "membrane", "third")

# gamma is defined for fits of this many points (the paper's 'Angel': 59,587
# fitted points); see BSplineFitter.fit.
REFERENCE_POINTS = 60_000

# Weights of the mixed partial terms of each tension functional:
# list of ((du, dv), weight) with du + dv = derivative order.
_TENSION_TERMS = {
    "thin_plate": (((2, 0), 1.0), ((1, 1), 2.0), ((0, 2), 1.0)),
    "membrane": (((1, 0), 1.0), ((0, 1), 1.0)),
    "third": (((3, 0), 1.0), ((2, 1), 3.0), ((1, 2), 3.0), ((0, 3), 1.0)),
}


# --------------------------------------------------------------------- knots
def open_uniform_knots(n_ctrl: int, degree: int = 3) -> np.ndarray:
    """Open (clamped) uniform knot vector on [0, 1].

    Returns
    -------
    knots : (n_ctrl + degree + 1,) float
    """
    if n_ctrl < degree + 1:
        raise FitError(f"a degree-{degree} B-spline needs at least {degree + 1} control points per direction, got {n_ctrl}")
    n_spans = n_ctrl - degree
    inner = np.linspace(0.0, 1.0, n_spans + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def find_span(x: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """Index s with knots[s] <= x < knots[s+1] (x = 1 goes to the last span).

    x : (m,) float in [0, 1] (values outside are clamped)
    Returns (m,) int in [degree, n_ctrl - 1].
    """
    n_ctrl = len(knots) - degree - 1
    s = np.searchsorted(knots, x, side="right") - 1
    return np.clip(s, degree, n_ctrl - 1)


def _raise_degree(G: np.ndarray, span: np.ndarray, knots: np.ndarray, q: int, x=None) -> np.ndarray:
    """One step of the degree recursion over the nonzero functions of a span.

    ``G`` (m, q) holds quantities F_{i, q-1} for i = s-q+1 .. s.  Returns (m, q+1)
    for i = s-q .. s:  with ``x`` given, the Cox-de Boor value recursion
    ``(x - t_i)/(t_{i+q} - t_i) F_i + (t_{i+q+1} - x)/(t_{i+q+1} - t_{i+1}) F_{i+1}``;
    without, the derivative rule ``q (F_i/(t_{i+q} - t_i) - F_{i+1}/(t_{i+q+1} - t_{i+1}))``.
    """
    m = G.shape[0]
    z = np.zeros((m, 1))
    Gl = np.hstack([z, G])  # F_i
    Gr = np.hstack([G, z])  # F_{i+1}
    i = span[:, None] - q + np.arange(q + 1)[None, :]
    d1 = knots[i + q] - knots[i]
    d2 = knots[i + q + 1] - knots[i + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        if x is None:
            a = np.where(d1 > 0, q / d1, 0.0)
            b = np.where(d2 > 0, -q / d2, 0.0)
        else:
            a = np.where(d1 > 0, (x[:, None] - knots[i]) / d1, 0.0)
            b = np.where(d2 > 0, (knots[i + q + 1] - x[:, None]) / d2, 0.0)
    return a * Gl + b * Gr


def basis_recursive(x: np.ndarray, knots: np.ndarray, degree: int = 3, n_derivs: int = 0):
    """Reference basis evaluation by the Cox-de Boor recursion (same contract as
    :func:`basis`); used to build the fast per-span tables and in tests."""
    x = np.clip(np.asarray(x, dtype=np.float64).ravel(), knots[0], knots[-1])
    span = find_span(x, knots, degree)
    m = x.shape[0]
    vals = [np.ones((m, 1))]
    for q in range(1, degree + 1):
        vals.append(_raise_degree(vals[-1], span, knots, q, x))
    B = np.zeros((n_derivs + 1, m, degree + 1))
    B[0] = vals[degree]
    for d in range(1, min(n_derivs, degree) + 1):
        G = vals[degree - d]
        for q in range(degree - d + 1, degree + 1):
            G = _raise_degree(G, span, knots, q)
        B[d] = G
    return span, B


_TABLES: dict = {}


def _span_tables(knots: np.ndarray, degree: int):
    """Per-span polynomial coefficients of the nonzero basis functions.

    Returns (breaks (n_spans+1,), coef (degree+1, n_spans, degree+1)) with
    ``N_{s-degree+a}(x) = sum_k coef[k, s', a] t^k`` on span s' (local t in
    [0, 1]), found exactly by interpolating the recursion at degree+1 nodes;
    k first, so that one power's coefficients at m points are one contiguous
    ``np.take``.
    """
    key = (knots.tobytes(), degree)
    hit = _TABLES.get(key)
    if hit is not None:
        return hit
    p1 = degree + 1
    # knot spans of nonzero length, in order; span index = degree + i for open knots
    spans = np.arange(degree, len(knots) - degree - 1)
    lo, hi = knots[spans], knots[spans + 1]
    tnodes = np.linspace(0.0, 1.0, p1)
    x = (lo[:, None] + (hi - lo)[:, None] * tnodes[None, :]).ravel()
    span_ids = np.repeat(spans, p1)
    # evaluate the recursion with the span forced (right end of a span belongs to it)
    m = x.shape[0]
    vals = [np.ones((m, 1))]
    for q in range(1, degree + 1):
        vals.append(_raise_degree(vals[-1], span_ids, knots, q, x))
    V = vals[degree].reshape(len(spans), p1, p1)  # (spans, node, a)
    vander = np.vander(tnodes, p1, increasing=True)  # (node, k)
    coef = np.ascontiguousarray(np.linalg.solve(vander[None], V).transpose(1, 0, 2))  # (k, spans, a)
    out = (np.concatenate([lo, hi[-1:]]), coef, spans)
    _TABLES[key] = out
    return out


def basis(x: np.ndarray, knots: np.ndarray, degree: int = 3, n_derivs: int = 0):
    """Nonzero basis functions and their derivatives at ``x``.

    Parameters
    ----------
    x : (m,) float (clamped to the knot range)
    knots : (n_ctrl + degree + 1,) float, clamped (open) knot vector
    n_derivs : int, highest derivative wanted (beyond degree: zeros).

    Returns
    -------
    span : (m,) int
        Basis functions ``span - degree .. span`` are the nonzero ones.
    B : (n_derivs + 1, m, degree + 1) float
        ``B[d, i, a]`` is the d-th derivative of N_{span_i - degree + a} at x_i.
    """
    x = np.clip(np.asarray(x, dtype=np.float64).ravel(), knots[0], knots[-1])
    breaks, coef, spans = _span_tables(knots, degree)
    span = find_span(x, knots, degree)
    si = span - degree
    h = breaks[si + 1] - breaks[si]
    t = (x - breaks[si]) / h
    C = [np.take(coef[k], si, axis=0) for k in range(degree + 1)]  # (m, a) each: N_a(t) = sum_k C[k] t^k
    B = np.zeros((n_derivs + 1, x.shape[0], degree + 1))
    tc = t[:, None]
    for d in range(min(n_derivs, degree) + 1):
        # d^d/dt^d t^k = k!/(k-d)! t^(k-d), summed by Horner's rule (no powers: they were half the time)
        acc = C[degree] * math.perm(degree, d)
        for k in range(degree - 1, d - 1, -1):
            acc *= tc
            acc += C[k] * math.perm(k, d) if d else C[k]
        B[d] = acc / h[:, None] ** d if d else acc
    return span, B


# ------------------------------------------------------------ design matrix
def _tensor_basis(uv: np.ndarray, knots_u: np.ndarray, knots_v: np.ndarray, degree: int):
    """The nonzero tensor-product basis values of each point and their columns:
    (span_u (m,), span_v (m,), values (m, (degree+1)^2), columns (m, (degree+1)^2)),
    ``columns = j * n_v + k`` in increasing order along each row."""
    uv = np.asarray(uv, dtype=np.float64)
    nv = len(knots_v) - degree - 1
    su, Bu = basis(uv[:, 0], knots_u, degree)
    sv, Bv = basis(uv[:, 1], knots_v, degree)
    m, p1 = uv.shape[0], degree + 1
    ar = np.arange(p1)
    cols = ((su[:, None] - degree + ar)[:, :, None] * nv + (sv[:, None] - degree + ar)[:, None, :]).reshape(m, -1)
    values = (Bu[0][:, :, None] * Bv[0][:, None, :]).reshape(m, -1)
    return su, sv, values, cols


def design_matrix(uv: np.ndarray, knots_u: np.ndarray, knots_v: np.ndarray, degree: int = 3) -> sp.csr_matrix:
    """Sparse collocation matrix of the tensor-product basis.

    uv : (m, 2) float in [0, 1]^2
    Returns A : (m, n_u * n_v) csr, ``A[i, j * n_v + k] = N_j(u_i) N_k(v_i)``.
    """
    _, _, values, cols = _tensor_basis(uv, knots_u, knots_v, degree)
    return _csr(values, cols, (len(knots_u) - degree - 1) * (len(knots_v) - degree - 1))


def _csr(values: np.ndarray, cols: np.ndarray, n: int) -> sp.csr_matrix:
    m, q = values.shape
    return sp.csr_matrix((values.ravel(), cols.ravel(), np.arange(0, m * q + 1, q)), shape=(m, n))


def _occupied(bounds: np.ndarray) -> list[tuple[int, int, int]]:
    """(cell, first, end) of each cell with points, from the (n_cells + 1,) start offsets of sorted points."""
    c = np.flatnonzero(np.diff(bounds))
    return list(zip(c.tolist(), bounds[c].tolist(), bounds[c + 1].tolist()))


class Collocation:
    """The tensor-product basis of one point set (uv (m, 2)) on one net.

    ``matrix`` is the design matrix (:func:`design_matrix`);
    :meth:`normal` assembles ``A^T W A`` directly in band storage, knot cell by
    knot cell: the points of one cell share their (degree + 1)^2 basis
    functions, so each cell is one small dense product (for 200k points
    0.01 s, against 0.5 s for the sparse product ``A.T @ A``).  Repeated fits
    of subsets of one point set (robust rounds, held-out copies) weight the
    points 0 or 1 instead of slicing the matrix.
    """

    def __init__(self, uv: np.ndarray, knots_u: np.ndarray, knots_v: np.ndarray, degree: int = 3):
        self.n_u, self.n_v = len(knots_u) - degree - 1, len(knots_v) - degree - 1
        su, sv, values, cols = _tensor_basis(uv, knots_u, knots_v, degree)
        p1 = degree + 1
        q = p1 * p1
        ar = np.arange(p1)
        self.matrix = _csr(values, cols, self.n_u * self.n_v)
        cells_v = self.n_v - degree
        n_cells = self._n_cells = (self.n_u - degree) * cells_v
        key = np.int16 if n_cells <= np.iinfo(np.int16).max else np.int64
        cell = ((su - degree) * cells_v + (sv - degree)).astype(key)
        self._order = np.argsort(cell, kind="stable")  # a radix sort for 16-bit cells (15 x faster at 60k points)
        self._bounds = np.searchsorted(cell[self._order], np.arange(n_cells + 1))
        self._sorted = np.take(values, self._order, axis=0)  # 2.5 x faster than values[order]
        self._cells = _occupied(self._bounds)
        cu, cv = np.divmod(np.arange(n_cells), cells_v)
        g = ((cu[:, None, None] + ar[:, None]) * self.n_v + (cv[:, None, None] + ar[None, :])).reshape(n_cells, q)
        rows, colg = np.broadcast_to(g[:, :, None], (n_cells, q, q)), np.broadcast_to(g[:, None, :], (n_cells, q, q))
        self._upper = (colg >= rows).ravel()  # band storage holds the upper triangle
        self.bandwidth = degree * self.n_v + degree
        n = self.n_u * self.n_v
        self._band_index = ((self.bandwidth + rows - colg) * n + colg).ravel()[self._upper]

    @property
    def shape(self) -> tuple[int, int]:
        return self.matrix.shape

    def normal(self, weights: np.ndarray | None = None) -> np.ndarray:
        """``A^T W A`` in upper band storage (``ab[bw + i - j, j]``, see
        :meth:`BSplineFitter.to_banded`); weights (m,) >= 0, default all 1
        (only the points of positive weight are summed)."""
        R, cells = self._sorted, self._cells
        if weights is not None:  # sqrt(W) A: each block is then R^T R, a symmetric product (2-3 x faster)
            w = np.take(np.asarray(weights, dtype=np.float64), self._order)
            kept = np.flatnonzero(w > 0)  # a point of zero weight adds zeros (held-out copies: most points)
            R = np.take(R, kept, axis=0) * np.sqrt(w[kept])[:, None]
            cells = _occupied(np.searchsorted(kept, self._bounds))
        q = R.shape[1]
        blocks = np.zeros((self._n_cells, q, q))
        for c, a, z in cells:
            Rc = R[a:z]
            blocks[c] = Rc.T @ Rc
        n = self.n_u * self.n_v
        ab = np.bincount(self._band_index, weights=blocks.ravel()[self._upper], minlength=(self.bandwidth + 1) * n)
        return ab.reshape(self.bandwidth + 1, n)

    def rhs(self, values: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """``A^T W values``; values (m, k)."""
        values = np.asarray(values, dtype=np.float64)
        return self.matrix.T @ (values if weights is None else values * np.asarray(weights)[:, None])


# ----------------------------------------------------------------- tension
def gram_matrix(knots: np.ndarray, degree: int, deriv: int) -> sp.csr_matrix:
    """Exact ``G[j, k] = int_0^1 N_j^(d)(x) N_k^(d)(x) dx`` (d = ``deriv``).

    Gauss-Legendre with ``degree + 1`` nodes per knot span integrates the
    degree-2p polynomial products exactly.

    Returns (n_ctrl, n_ctrl) csr, banded with half-bandwidth ``degree``.
    """
    n_ctrl = len(knots) - degree - 1
    breaks = np.unique(knots)
    a, b = breaks[:-1], breaks[1:]
    gx, gw = np.polynomial.legendre.leggauss(degree + 1)
    x = (0.5 * (b - a)[:, None] * gx[None, :] + 0.5 * (a + b)[:, None]).ravel()
    w = (0.5 * (b - a)[:, None] * gw[None, :]).ravel()
    span, B = basis(x, knots, degree, n_derivs=deriv)
    D = B[deriv]  # (q, p1)
    idx = span[:, None] - degree + np.arange(degree + 1)
    rows = np.repeat(idx[:, :, None], degree + 1, axis=2).ravel()
    cols = np.repeat(idx[:, None, :], degree + 1, axis=1).ravel()
    vals = (w[:, None, None] * D[:, :, None] * D[:, None, :]).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_ctrl, n_ctrl))


def tension_matrix(knots_u: np.ndarray, knots_v: np.ndarray, degree: int = 3, kind: str = "thin_plate") -> sp.csr_matrix:
    """Matrix E with ``T(S) = sum over x, y, z of c^T E c`` for the tension ``kind``.

    With index ``j * n_v + k`` for control point s_jk, a term
    ``w * int (d^a/du^a d^b/dv^b S)^2`` contributes ``w * kron(G_a(u), G_b(v))``.

    Returns (n_u * n_v, n_u * n_v) csr, symmetric positive semi-definite.
    """
    if kind not in _TENSION_TERMS:
        raise FitError(f"tension must be one of {TENSIONS}, got {kind!r}")
    cache_u: dict[int, sp.csr_matrix] = {}
    cache_v: dict[int, sp.csr_matrix] = {}
    E = None
    for (a, b), wt in _TENSION_TERMS[kind]:
        Gu = cache_u.setdefault(a, gram_matrix(knots_u, degree, a))
        Gv = cache_v.setdefault(b, gram_matrix(knots_v, degree, b))
        term = wt * sp.kron(Gu, Gv, format="csr")
        E = term if E is None else E + term
    return E.tocsr()


# ------------------------------------------------------------------ surface
#: Points a surface evaluates together: their arrays stay in the cache (see
#: :data:`FOOT_CHUNK`), and the chunks run on every core.
EVAL_CHUNK = 16_384


@dataclass
class BSplineSurface:
    """A tensor-product B-spline surface on [0, 1]^2.

    control : (n_u, n_v, 3) float, control points s_jk.
    """

    control: np.ndarray
    degree: int = 3
    knots_u: np.ndarray = field(default=None)
    knots_v: np.ndarray = field(default=None)

    def __post_init__(self):
        self.control = np.asarray(self.control, dtype=np.float64)
        if self.control.ndim != 3 or self.control.shape[2] != 3:
            raise FitError(f"control must be (n_u, n_v, 3), got shape {self.control.shape}")
        if self.knots_u is None:
            self.knots_u = open_uniform_knots(self.control.shape[0], self.degree)
        if self.knots_v is None:
            self.knots_v = open_uniform_knots(self.control.shape[1], self.degree)

    @property
    def shape(self) -> tuple[int, int]:
        return self.control.shape[:2]

    def derivatives(self, uv: np.ndarray, order: int = 0, chunk: int = EVAL_CHUNK) -> np.ndarray:
        """Partial derivatives up to total ``order``.

        uv : (m, 2) float
        Returns D : (order + 1, order + 1, m, 3); ``D[a, b]`` is
        d^(a+b) S / du^a dv^b (entries with a + b > order are zero).
        ``chunk`` points are evaluated together, the chunks on every core
        (:func:`~meshfilters.core.threads.each_chunk`).
        """
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        m = uv.shape[0]
        out = np.zeros((order + 1, order + 1, m, 3))
        each_chunk(lambda part: self._derivatives_into(out[:, :, part], uv[part], order), m, chunk)
        return out

    def _derivatives_into(self, out: np.ndarray, uv: np.ndarray, order: int) -> None:
        """:meth:`derivatives` of one chunk uv (k, 2), written into ``out`` (order + 1, order + 1, k, 3)."""
        p = self.degree
        su, Bu = basis(uv[:, 0], self.knots_u, p, order)
        sv, Bv = basis(uv[:, 1], self.knots_v, p, order)
        k = uv.shape[0]
        if self.control.shape[:2] == (p + 1, p + 1):  # one polynomial piece (a base surface): no gather
            for a in range(order + 1):
                Cu = (Bu[a] @ self.control.reshape(p + 1, -1)).reshape(k, p + 1, 3)
                for b in range(order + 1 - a):
                    out[a, b] = np.einsum("mb,mbk->mk", Bv[b], Cu)
            return
        ar = np.arange(p + 1)
        nv = self.control.shape[1]
        flat = ((su[:, None] - p + ar)[:, :, None] * nv + (sv[:, None] - p + ar)[:, None, :]).reshape(-1)
        C = np.take(self.control.reshape(-1, 3), flat, axis=0).reshape(k, p + 1, p + 1, 3)
        for a in range(order + 1):
            Cu = np.einsum("ma,mabk->mbk", Bu[a], C)  # contract u first, reuse for every v-derivative
            for b in range(order + 1 - a):
                out[a, b] = np.einsum("mb,mbk->mk", Bv[b], Cu)

    def evaluate(self, uv: np.ndarray) -> np.ndarray:
        """Surface points. uv : (m, 2) -> (m, 3)."""
        return self.derivatives(uv, 0)[0, 0]

    def normals(self, uv: np.ndarray) -> np.ndarray:
        """Unit normals ``S_u x S_v / |S_u x S_v|``. uv : (m, 2) -> (m, 3)."""
        return self.points_and_normals(uv)[1]

    def points_and_normals(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface points and unit normals from one evaluation. uv : (m, 2) -> ((m, 3), (m, 3))."""
        D = self.derivatives(uv, 1)
        n = np.cross(D[1, 0], D[0, 1])
        return D[0, 0], n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def grid(self, resolution: int = 64):
        """Triangulated sample of the surface for display.

        Returns vertices (r*r, 3), faces (2*(r-1)^2, 3) int32 and uv (r*r, 2).
        """
        t = np.linspace(0.0, 1.0, resolution)
        uu, vv = np.meshgrid(t, t, indexing="ij")
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        return self.evaluate(uv), grid_faces(resolution, resolution), uv


def grid_faces(nu: int, nv: int) -> np.ndarray:
    """Faces of an (nu x nv) vertex grid indexed ``j * nv + k``, normals along
    (d/du) x (d/dv).  Returns (2 (nu-1)(nv-1), 3) int32."""
    j, k = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="ij")
    a = (j * nv + k).ravel()
    b = a + nv  # (j+1, k)
    c = b + 1  # (j+1, k+1)
    d = a + 1  # (j, k+1)
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]).astype(np.int32)


# --------------------------------------------------------------------- fit
@dataclass
class FitReport:
    """What a fit reports: ``eps_B`` mean absolute residual of the fitted points,
    ``zero_weakness`` control points with no data in their support (Weiss's
    sigma = 0), ``rcond`` a reciprocal condition estimate of the system and the
    wall time in seconds."""

    n_points: int
    eps_B: float
    rms: float
    zero_weakness: int
    rcond: float
    seconds: float


class BSplineFitter:
    """Precomputed pieces for repeated penalised fits on one control net.

    Refitting with another set of points (a new ignore area) or another gamma
    reuses the knots and the tension matrix.

    Parameters
    ----------
    n_u, n_v : int, control points per direction (>= degree + 1).
    degree : int, 3 for bicubic.
    tension : {'thin_plate', 'membrane', 'third'}
    """

    def __init__(self, n_u: int = 16, n_v: int = 16, degree: int = 3, tension: str = "thin_plate"):
        self.n_u, self.n_v, self.degree, self.tension = int(n_u), int(n_v), int(degree), tension
        self.knots_u = open_uniform_knots(self.n_u, degree)
        self.knots_v = open_uniform_knots(self.n_v, degree)
        self.E = tension_matrix(self.knots_u, self.knots_v, degree, tension)
        # half-bandwidth of the normal matrix with index j * n_v + k
        self.bandwidth = degree * self.n_v + degree
        self._E_banded = self.to_banded(self.E)

    def to_banded(self, M: sp.spmatrix) -> np.ndarray:
        """Upper band storage (scipy.linalg.cholesky_banded's) of a symmetric
        (n_u n_v, n_u n_v) matrix on this net: ``ab[bw + i - j, j] = M[i, j]``."""
        n = M.shape[0]
        bw = self.bandwidth
        ab = np.zeros((bw + 1, n))
        Mc = M.tocoo()
        keep = (Mc.col >= Mc.row) & (Mc.col - Mc.row <= bw)
        np.add.at(ab, (bw + Mc.row[keep] - Mc.col[keep], Mc.col[keep]), Mc.data[keep])
        return ab

    def solve_banded(self, ab: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, float]:
        """Control points (n_u, n_v, 3) solving ``M c = rhs`` for the banded
        :meth:`to_banded` ``ab`` of M, and a reciprocal condition estimate of M
        scaled to unit diagonal.  Raises FitError when M is (numerically) singular."""
        bw = self.bandwidth
        d = np.sqrt(np.maximum(ab[bw], 1e-300))
        # d of each entry's row i = j - bw + k, as a view (row k of the window is d from k - bw);
        # entries with i < 0 lie outside M (to_banded and normal leave them 0, LAPACK never
        # reads them) and are divided by 1
        d_row = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.ones(bw), d]), ab.shape[1])
        scaled = ab / (d_row * d[None, :])
        try:
            # a tiny banded system: BLAS threads only contend (seen: 1.6 s vs 0.1 ms)
            with one_blas_thread():
                cb = scipy.linalg.cholesky_banded(scaled, lower=False, check_finite=False)  # a NaN: rcond below
        except np.linalg.LinAlgError:
            raise FitError("the fitting system is singular (not positive definite): too few points for the control net or gamma too small over a hole") from None
        diag = cb[-1]
        rcond = float((diag.min() / diag.max()) ** 2)
        if np.isnan(rcond):
            raise FitError("the fitting system holds NaN or infinite values: check the points, weights and gamma")
        if not np.isfinite(rcond) or rcond < 1e-13:
            raise FitError(f"the fitting system is numerically singular (reciprocal condition {rcond:.1e}): "
                           "increase gamma or reduce the control net")
        with one_blas_thread():
            c = scipy.linalg.cho_solve_banded((cb, False), rhs / d[:, None], check_finite=False) / d[:, None]
        if not np.isfinite(c).all():
            raise FitError("the fitted control points are not finite: check the points for NaN or infinite values")
        return c.reshape(self.n_u, self.n_v, 3), rcond

    def fit(self, uv: np.ndarray, points: np.ndarray, gamma: float = 1e-3, weights: np.ndarray | None = None,
            reference_points: int | None = REFERENCE_POINTS, design: "Collocation | None" = None,
            measure: bool = True):
        """Penalised least-squares fit
        ``min (m_ref / m) sum w_i |S(u_i,v_i) - p_i|^2 + gamma T(S)``
        (m = sum of the weights, or the number of points).

        Solves ``((m_ref/m) A^T W A + gamma E) c = (m_ref/m) A^T W P`` for x, y, z
        together with a banded Cholesky factorisation.  With the data term a
        plain sum (the paper's Eq. 2, ``reference_points=None``) the same gamma
        smooths less the denser the scan; scaling it by ``m_ref / m`` makes
        gamma mean what it meant for the paper's ~60k-point fits at any density
        (for m = m_ref it is exactly the paper's functional).

        Parameters
        ----------
        uv : (m, 2) float in [0, 1]^2
        points : (m, 3) float
        gamma : float >= 0
        weights : (m,) float >= 0, optional
        reference_points : int or None
            m_ref; None for the unscaled sum.
        design : Collocation, optional
            The :class:`Collocation` of ``uv`` on this net, when the caller
            has it already (repeated fits of one point set with other weights).
        measure : bool
            Whether the report measures the fitted points' residuals (its
            ``eps_B`` and ``rms``; NaN without): a third of a robust round's
            time on 100k points, where only the surface is wanted.

        Returns
        -------
        surface : BSplineSurface
        report : FitReport

        Raises
        ------
        FitError
            No points, fewer points than control points with gamma = 0, or a
            singular / numerically ill-posed system (e.g. gamma = 0 over a hole).
        """
        t0 = time.perf_counter()
        uv = np.asarray(uv, dtype=np.float64)
        P = np.asarray(points, dtype=np.float64)
        if uv.ndim != 2 or uv.shape[1] != 2 or P.shape != (uv.shape[0], 3):
            raise FitError(f"uv must be (m, 2) and points (m, 3) with the same m, got {uv.shape} and {P.shape}")
        m = uv.shape[0]
        n = self.n_u * self.n_v
        if m == 0:
            raise FitError("no points to fit: the fitting region (rectangle minus ignore area) is empty")
        if not np.all(np.isfinite(uv)) or not np.all(np.isfinite(P)):
            raise FitError("points or parameters contain NaN or inf")
        if gamma < 0:
            raise FitError(f"gamma must be >= 0, got {gamma}")
        m_fit = m if weights is None else int(np.count_nonzero(np.asarray(weights) > 0))
        if gamma == 0 and m_fit < n:
            raise FitError(f"{m_fit} points cannot determine {self.n_u}x{self.n_v} = {n} control points with gamma = 0")
        colloc = Collocation(uv, self.knots_u, self.knots_v, self.degree) if design is None else design
        if colloc.shape != (m, n):
            raise FitError(f"the design matrix is {colloc.shape}, not ({m}, {n}) for these points and this net")
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64).ravel()
            if w.shape != (m,) or np.any(w < 0):
                raise FitError("weights must be (m,) and non-negative")
        ab = colloc.normal(w)
        zero_weakness = int(np.count_nonzero(ab[self.bandwidth] <= 0))
        if gamma == 0 and zero_weakness:
            raise FitError(
                f"{zero_weakness} of {n} control points have no data in their support and gamma = 0: "
                "the system is singular (use gamma > 0 to bridge the ignore area)"
            )
        if reference_points:
            m_eff = float(w.sum()) if w is not None else float(m)  # weights count as repeats
            gamma = gamma * m_eff / float(reference_points)  # same minimiser as scaling the data term
        control, rcond = self.solve_banded(ab + gamma * self._E_banded, colloc.rhs(P, w))
        surf = BSplineSurface(control, self.degree, self.knots_u, self.knots_v)
        eps_b = rms = float("nan")
        if measure:
            resid = np.linalg.norm(colloc.matrix @ control.reshape(n, 3) - P, axis=1)
            if w is not None:
                resid = resid[w > 0]  # the fitted points
            eps_b, rms = float(resid.mean()), float(np.sqrt((resid ** 2).mean()))
        rep = FitReport(n_points=m_fit, eps_B=eps_b, rms=rms, zero_weakness=zero_weakness, rcond=rcond,
                        seconds=time.perf_counter() - t0)
        return surf, rep


# -------------------------------------------------------------- foot points
@dataclass
class FootPoints:
    """Closest points on a surface.

    uv : (m, 2) parameters of the foot points, clamped to [0, 1]^2.
    points : (m, 3) the foot points S(uv).
    normals : (m, 3) unit surface normals there.
    distance : (m,) unsigned distance |p - S(uv)|.
    converged : (m,) bool, step below tolerance or stationary on the boundary.
    iterations : int, Newton iterations used.
    """

    uv: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    distance: np.ndarray
    converged: np.ndarray
    iterations: int


def _newton_step(D: np.ndarray, r: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """One Newton step of ``|S - p|^2 / 2`` from ``uv`` (k, 2) with
    the surface derivatives ``D`` (order 2) and residuals ``r = S - p`` there:
    the exact Hessian ``J^T J + sum_k r_k Hess(S_k)`` where it is positive
    definite, the Gauss-Newton ``J^T J`` elsewhere; on the [0, 1]^2 border a
    1-D step along the free coordinate.  Returns the new parameters, clamped,
    and where the step was a full Newton step inside the square (where the
    next step can be predicted from this one)."""
    Su, Sv = D[1, 0], D[0, 1]
    g0 = np.einsum("ij,ij->i", r, Su)
    g1 = np.einsum("ij,ij->i", r, Sv)
    Huu = np.einsum("ij,ij->i", Su, Su)
    Huv = np.einsum("ij,ij->i", Su, Sv)
    Hvv = np.einsum("ij,ij->i", Sv, Sv)
    Nuu = Huu + np.einsum("ij,ij->i", r, D[2, 0])
    Nuv = Huv + np.einsum("ij,ij->i", r, D[1, 1])
    Nvv = Hvv + np.einsum("ij,ij->i", r, D[0, 2])
    pd = (Nuu > 0) & (Nuu * Nvv - Nuv ** 2 > 1e-12 * (Huu * Hvv + 1e-300))
    Auu = np.where(pd, Nuu, Huu)
    Auv = np.where(pd, Nuv, Huv)
    Avv = np.where(pd, Nvv, Hvv)
    det = Auu * Avv - Auv ** 2
    det = np.where(np.abs(det) > 1e-300, det, 1e-300)
    du = -(Avv * g0 - Auv * g1) / det
    dv = -(-Auv * g0 + Auu * g1) / det
    out_u = ((uv[:, 0] <= 0.0) & (du < 0)) | ((uv[:, 0] >= 1.0) & (du > 0))
    out_v = ((uv[:, 1] <= 0.0) & (dv < 0)) | ((uv[:, 1] >= 1.0) & (dv > 0))
    du, dv = (np.where(out_u, 0.0, np.where(out_v, -g0 / np.maximum(Auu, 1e-300), du)),
              np.where(out_v, 0.0, np.where(out_u, -g1 / np.maximum(Avv, 1e-300), dv)))
    raw = uv + np.column_stack([du, dv])
    inside = np.all((raw > 0.0) & (raw < 1.0), axis=1) & ~out_u & ~out_v
    return np.clip(raw, 0.0, 1.0), pd & inside


def _moved_to(D: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface points and unit normals a parameter step ``d`` (k, 2) away from
    where the derivatives ``D`` (order 2) were evaluated, by Taylor's formula
    (points to second order, normals to first): for the last step of a
    converged point (below ``tol`` or predicted to be) the errors are of the
    order of the step cubed and squared, so no new evaluation is needed."""
    du, dv = d[:, :1], d[:, 1:]
    S = (D[0, 0] + D[1, 0] * du + D[0, 1] * dv
         + 0.5 * (D[2, 0] * du * du + 2.0 * D[1, 1] * du * dv + D[0, 2] * dv * dv))
    n = np.cross(D[1, 0] + D[2, 0] * du + D[1, 1] * dv, D[0, 1] + D[1, 1] * du + D[0, 2] * dv)
    return S, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


#: Points projected together by :func:`foot_points`: the Newton arrays of a
#: chunk stay in the cache and in the allocator's free lists (whole-scan
#: arrays were fresh pages on every call: 1.7 -> 1.0 s for 400k points).
FOOT_CHUNK = 16_384


def foot_points(surface: BSplineSurface, points: np.ndarray, uv0: np.ndarray, max_iter: int = 30,
                tol: float = 1e-7, chunk: int = FOOT_CHUNK) -> FootPoints:
    """Project points onto ``surface``: damped Newton on ``f = |S(u,v) - p|^2 / 2``.

    Starting from ``uv0`` (e.g. the parametrisation), each iteration takes a
    Newton step (:func:`_newton_step`) and, where the distance grew, halves the
    last step instead of taking a new one.  A point has converged when its
    step is below ``tol`` (in parameter units) or, after two full Newton steps
    inside the square, the next one is predicted to be: ``step^2 / previous
    step`` bounds it for linear convergence and overestimates it for Newton's
    quadratic one (on the square's border, after a halved step or a
    Gauss-Newton step only ``tol`` decides).  Its foot point and normal
    follow from the last evaluation by Taylor's formula (:func:`_moved_to`).
    Vectorised over ``chunk`` points at a time, the chunks on every core
    (:func:`~meshfilters.core.threads.each_chunk`); only unconverged points
    are re-evaluated.

    points : (m, 3) float, uv0 : (m, 2) float
    """
    P = np.asarray(points, dtype=np.float64)
    m = P.shape[0]
    uv = np.clip(np.asarray(uv0, dtype=np.float64).reshape(-1, 2).copy(), 0.0, 1.0)
    if uv.shape != (m, 2):
        raise FitError(f"uv0 must be ({m}, 2), got {uv.shape}")
    F, N = np.zeros((m, 3)), np.zeros((m, 3))
    converged = np.zeros(m, dtype=bool)

    def project(part):
        converged[part], iterations = _project(surface, P[part], uv[part], F[part], N[part], max_iter, tol)
        return iterations

    it_used = max(each_chunk(project, m, chunk), default=0)
    dist = np.linalg.norm(P - F, axis=1)
    return FootPoints(uv=uv, points=F, normals=N, distance=dist, converged=converged, iterations=it_used)


def _project(surface, P, uv, F, N, max_iter, tol) -> tuple[np.ndarray, int]:
    """The iterations of :func:`foot_points` on one chunk: ``uv`` (k, 2) is
    updated in place, ``F`` and ``N`` (k, 3) are filled with the foot points
    and normals.  Returns (converged (k,) bool, iterations)."""
    m = P.shape[0]
    converged = np.zeros(m, dtype=bool)
    settled = np.zeros(m, dtype=bool)  # foot point and normal known without a new evaluation
    f_prev = np.full(m, np.inf)
    last_step = np.zeros(m)  # no previous step: nothing predicted
    uv_prev = uv.copy()
    halvings = np.zeros(m, dtype=np.int32)
    active = np.arange(m)
    it_used = 0
    for it in range(max_iter):
        if active.size == 0:
            break
        it_used = it + 1
        D = surface.derivatives(uv[active], 2)
        r = D[0, 0] - P[active]
        f = np.einsum("ij,ij->i", r, r)
        worse = f > f_prev[active] * (1 + 1e-12) + 1e-30
        # backtrack where the last step made things worse
        wi = active[worse]
        uv[wi] = 0.5 * (uv_prev[wi] + uv[wi])
        halvings[wi] += 1
        give_up = wi[halvings[wi] > 30]
        uv[give_up] = uv_prev[give_up]
        converged[give_up] = True
        last_step[wi] = 0.0  # a halved step says nothing of the next one
        ok = ~worse
        ai, a_uv, Dk = active[ok], uv[active[ok]], D[:, :, ok]
        new, newton = _newton_step(Dk, r[ok], a_uv)
        moved = np.abs(new - a_uv).max(axis=1)
        done = (moved < tol) | (newton & (moved * moved < tol * last_step[ai]))
        F[ai[done]], N[ai[done]] = _moved_to(Dk[:, :, done], new[done] - a_uv[done])
        uv_prev[ai], f_prev[ai], uv[ai] = a_uv, f[ok], new
        last_step[ai], halvings[ai] = np.where(newton, moved, 0.0), 0  # only a Newton step predicts the next
        converged[ai[done]] = settled[ai[done]] = True
        active = active[~converged[active]]
    rest = np.flatnonzero(~settled)  # gave up or out of iterations: evaluate where they stopped
    if rest.size:
        F[rest], N[rest] = surface.points_and_normals(uv[rest])
    return converged, it_used

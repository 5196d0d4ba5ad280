"""Tests for meshfilters.core.bspline: basis, design and tension matrices, the
penalised fit and foot-point projection.

Oracles: scipy.interpolate.BSpline (basis values and derivatives), the
module's own Cox-de Boor reference, closed-form Gram entries of uniform cubic
B-splines, analytic tension integrals of polynomials the spline reproduces
exactly, and a brute-force dense-sampling + bounded-optimiser foot point.
"""
import numpy as np
import pytest
import scipy.optimize
from scipy.interpolate import BSpline

from meshfilters.core.bspline import (
    BSplineFitter,
    BSplineSurface,
    Collocation,
    basis,
    basis_recursive,
    design_matrix,
    find_span,
    foot_points,
    gram_matrix,
    grid_faces,
    open_uniform_knots,
    tension_matrix,
)
from meshfilters.errors import FitError


# ------------------------------------------------------------------ helpers
def sample_points(knots, rng, n_random=300):
    """Random abscissae plus 0, 1 and every interior knot."""
    return np.concatenate([rng.uniform(0.0, 1.0, n_random), [0.0, 1.0], np.unique(knots)[1:-1]])


def scipy_dense(x, knots, degree, deriv):
    """(m, n_ctrl): d-th derivative of every basis function, by scipy."""
    n_ctrl = len(knots) - degree - 1
    return BSpline(knots, np.eye(n_ctrl), degree)(x, nu=deriv)


def scatter(span, B, n_ctrl, degree):
    """Dense (n_derivs+1, m, n_ctrl) from the (span, B) of ``basis``."""
    nd, m, p1 = B.shape
    D = np.zeros((nd, m, n_ctrl))
    cols = span[:, None] - degree + np.arange(p1)
    rows = np.repeat(np.arange(m)[:, None], p1, axis=1)
    for d in range(nd):
        D[d, rows, cols] = B[d]
    return D


def poly_coefficients(power, knots, degree=3):
    """B-spline coefficients of x**power (exact: the spline space holds it),
    by least squares on a dense sample with scipy's design matrix."""
    x = np.linspace(0.0, 1.0, 401)
    A = BSpline.design_matrix(x, knots, degree).toarray()
    c, *_ = np.linalg.lstsq(A, x ** power, rcond=None)
    return c


def poly_control(terms_xyz, knots_u, knots_v):
    """Control net (n_u, n_v, 3) of S with components sum coef * u**i * v**j,
    ``terms_xyz`` a list of three lists of (coef, i, j)."""
    nu, nv = len(knots_u) - 4, len(knots_v) - 4
    C = np.zeros((nu, nv, 3))
    for k, terms in enumerate(terms_xyz):
        for coef, i, j in terms:
            C[:, :, k] += coef * np.outer(poly_coefficients(i, knots_u), poly_coefficients(j, knots_v))
    return C


def eval_poly(coef, uv, du=0, dv=0):
    """sum_ij coef[i, j] u^i v^j differentiated du times in u and dv in v; coef (4, 4)."""
    u, v = uv[:, 0], uv[:, 1]
    out = np.zeros(len(uv))
    for i in range(du, 4):
        for j in range(dv, 4):
            fi = np.prod(np.arange(i - du + 1, i + 1)) if du else 1.0
            fj = np.prod(np.arange(j - dv + 1, j + 1)) if dv else 1.0
            out += coef[i, j] * fi * fj * u ** (i - du) * v ** (j - dv)
    return out


def greville(knots, degree=3):
    n = len(knots) - degree - 1
    return np.array([knots[j + 1:j + degree + 1].mean() for j in range(n)])


# -------------------------------------------------------------------- knots
def test_open_uniform_knots_are_clamped_and_uniform():
    t = open_uniform_knots(7, 3)
    np.testing.assert_array_equal(t, [0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1])
    with pytest.raises(FitError, match="at least 4 control points"):
        open_uniform_knots(3, 3)


def test_find_span_half_open_and_last_span_closed():
    t = open_uniform_knots(7, 3)
    s = find_span(np.array([0.0, 0.1, 0.25, 0.5, 0.999, 1.0]), t, 3)
    np.testing.assert_array_equal(s, [3, 3, 4, 5, 6, 6])


# -------------------------------------------------------------------- basis
@pytest.mark.parametrize("degree", [2, 3])
@pytest.mark.parametrize("n_ctrl", [4, 5, 7, 12, 20])
def test_basis_matches_scipy_values_and_derivatives(n_ctrl, degree, rng):
    t = open_uniform_knots(n_ctrl, degree)
    x = sample_points(t, rng)
    span, B = basis(x, t, degree, n_derivs=3)
    D = scatter(span, B, n_ctrl, degree)
    h = 1.0 / (n_ctrl - degree)
    for d in range(4):
        ref = scipy_dense(x, t, degree, d)
        # derivatives grow like h**-d: compare relative to that scale
        np.testing.assert_allclose(D[d], ref, rtol=0, atol=1e-11 * h ** -d, err_msg=f"derivative {d}")


@pytest.mark.parametrize("n_ctrl", [4, 6, 11])
def test_basis_matches_recursive_reference(n_ctrl, rng):
    t = open_uniform_knots(n_ctrl, 3)
    x = sample_points(t, rng)
    s1, B1 = basis(x, t, 3, n_derivs=4)
    s2, B2 = basis_recursive(x, t, 3, n_derivs=4)
    np.testing.assert_array_equal(s1, s2)
    h = 1.0 / (n_ctrl - 3)
    for d in range(5):
        np.testing.assert_allclose(B1[d], B2[d], rtol=0, atol=1e-11 * h ** -min(d, 3))
    # beyond the degree every derivative vanishes
    assert np.all(B1[4] == 0.0)


def test_basis_partition_of_unity_and_clamping(rng):
    t = open_uniform_knots(9, 3)
    x = sample_points(t, rng)
    _, B = basis(x, t, 3, n_derivs=3)
    np.testing.assert_allclose(B[0].sum(axis=1), 1.0, rtol=0, atol=1e-14)
    for d in (1, 2, 3):
        np.testing.assert_allclose(B[d].sum(axis=1), 0.0, rtol=0, atol=1e-9)
    assert np.all(B[0] >= -1e-15)
    # values outside [0, 1] are clamped to the ends
    _, Bo = basis(np.array([-0.5, 1.5]), t, 3)
    _, Be = basis(np.array([0.0, 1.0]), t, 3)
    np.testing.assert_array_equal(Bo, Be)


def test_basis_does_not_modify_input():
    x = np.array([0.3, -0.2, 1.4])
    keep = x.copy()
    basis(x, open_uniform_knots(6), 3, 2)
    np.testing.assert_array_equal(x, keep)


# ------------------------------------------------------------ design matrix
def test_design_matrix_rows_sum_to_one_and_match_dense_tensor_product(rng):
    nu, nv = 7, 5
    tu, tv = open_uniform_knots(nu), open_uniform_knots(nv)
    # every pair of (random, 0, 1, knot) abscissae in u and in v
    uu, vv = np.meshgrid(sample_points(tu, rng, 40), sample_points(tv, rng, 40), indexing="ij")
    uv = np.vstack([np.column_stack([uu.ravel(), vv.ravel()]), [[0, 0], [1, 1], [0, 1], [1, 0]]])
    A = design_matrix(uv, tu, tv)
    assert A.shape == (len(uv), nu * nv)
    np.testing.assert_allclose(np.asarray(A.sum(axis=1)).ravel(), 1.0, rtol=0, atol=1e-14)
    Nu = scipy_dense(uv[:, 0], tu, 3, 0)
    Nv = scipy_dense(uv[:, 1], tv, 3, 0)
    dense = np.einsum("mj,mk->mjk", Nu, Nv).reshape(len(uv), nu * nv)
    np.testing.assert_allclose(A.toarray(), dense, rtol=0, atol=1e-14)
    # corners are interpolated by the corner control points
    np.testing.assert_allclose(A[-4:].toarray()[:, [0, nu * nv - 1, nv - 1, (nu - 1) * nv]], np.eye(4), atol=1e-14)


# ----------------------------------------------------------------- tension
CUBIC_GRAM = {
    # interior rows of uniform cubic B-splines, offsets 0..3, with knot spacing h
    0: (np.array([151 / 315, 397 / 1680, 1 / 42, 1 / 5040]), 1),     # times h
    1: (np.array([2 / 3, -1 / 8, -1 / 5, -1 / 120]), -1),            # over h
    2: (np.array([8 / 3, -3 / 2, 0.0, 1 / 6]), -3),                  # over h^3
}


@pytest.mark.parametrize("deriv", [0, 1, 2])
@pytest.mark.parametrize("n_ctrl", [11, 14])
def test_gram_matrix_closed_forms_for_interior_rows(n_ctrl, deriv):
    t = open_uniform_knots(n_ctrl, 3)
    h = 1.0 / (n_ctrl - 3)
    G = gram_matrix(t, 3, deriv).toarray()
    expected, power = CUBIC_GRAM[deriv]
    # rows j whose function and the next three have all-simple knots: 3 <= j, j + 3 <= n_ctrl - 4
    for j in range(3, n_ctrl - 6):
        got = G[j, j:j + 4] / h ** power
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(G[j, j + 4:], 0.0, atol=0)


@pytest.mark.parametrize("degree", [2, 3])
@pytest.mark.parametrize("deriv", [0, 1, 2, 3])
def test_gram_matrix_matches_quadrature_of_scipy_basis(degree, deriv):
    n_ctrl = 9
    t = open_uniform_knots(n_ctrl, degree)
    G = gram_matrix(t, degree, deriv)
    breaks = np.unique(t)
    gx, gw = np.polynomial.legendre.leggauss(10)
    ref = np.zeros((n_ctrl, n_ctrl))
    for a, b in zip(breaks[:-1], breaks[1:]):
        x = 0.5 * (b - a) * gx + 0.5 * (a + b)
        D = scipy_dense(x, t, degree, deriv)
        ref += (D * (0.5 * (b - a) * gw)[:, None]).T @ D
    scale = max(np.abs(ref).max(), 1.0)
    np.testing.assert_allclose(G.toarray(), ref, rtol=0, atol=1e-12 * scale)
    Gd = G.toarray()
    np.testing.assert_allclose(Gd, Gd.T, rtol=0, atol=1e-15 * scale)  # symmetric up to summation order
    # banded with half-bandwidth = degree
    j, k = np.nonzero(Gd)
    assert np.all(np.abs(j - k) <= degree)
    if deriv > degree:
        assert j.size == 0


@pytest.mark.parametrize("kind, nullity", [("thin_plate", 3), ("membrane", 1), ("third", 6)])
def test_tension_matrix_symmetric_psd_with_polynomial_nullspace(kind, nullity):
    tu, tv = open_uniform_knots(6), open_uniform_knots(8)
    E = tension_matrix(tu, tv, 3, kind).toarray()
    assert E.shape == (48, 48)
    np.testing.assert_allclose(E, E.T, rtol=0, atol=1e-12 * np.abs(E).max())
    w = np.linalg.eigvalsh(E)
    assert w.min() >= -1e-10 * w.max()
    # null space: affine functions (thin plate), constants (membrane), quadratics (third)
    assert int(np.sum(w < 1e-9 * w.max())) == nullity


def test_tension_matrix_rejects_unknown_kind():
    t = open_uniform_knots(5)
    with pytest.raises(FitError, match="tension must be one of"):
        tension_matrix(t, t, 3, "bending")


def energy(E, control):
    c = control.reshape(-1, 3)
    return float(sum(c[:, k] @ (E @ c[:, k]) for k in range(3)))


@pytest.mark.parametrize("kind, terms, analytic", [
    # S = (u^2, u v, v^3): S_uu^2 + 2 S_uv^2 + S_vv^2 integrates to 4 + 2 + 12
    ("thin_plate", [[(1, 2, 0)], [(1, 1, 1)], [(1, 0, 3)]], 18.0),
    # S = (u^3 v, 0, 0): int 36 u^2 v^2 + 2 * 9 u^4 = 4 + 18/5
    ("thin_plate", [[(1, 3, 1)], [], []], 7.6),
    # S = (u^2 + v, 0, u v): int (4u^2 + 1) + (v^2 + u^2) = 7/3 + 2/3
    ("membrane", [[(1, 2, 0), (1, 0, 1)], [], [(1, 1, 1)]], 3.0),
    # S = (u^3 + u^2 v, v^3, u v^2): int 36 + 3*4, 36, 3*4
    ("third", [[(1, 3, 0), (1, 2, 1)], [(1, 0, 3)], [(1, 1, 2)]], 96.0),
])
def test_tension_energy_of_polynomial_surfaces_equals_analytic_integral(kind, terms, analytic):
    tu, tv = open_uniform_knots(6), open_uniform_knots(9)
    C = poly_control(terms, tu, tv)
    E = tension_matrix(tu, tv, 3, kind)
    assert energy(E, C) == pytest.approx(analytic, rel=1e-9)


def test_thin_plate_energy_of_a_plane_is_zero(rng):
    tu, tv = open_uniform_knots(7), open_uniform_knots(10)
    a, b, c = rng.normal(size=(3, 3)) * 10
    C = a + b * greville(tu)[:, None, None] + c * greville(tv)[None, :, None]
    E = tension_matrix(tu, tv, 3, "thin_plate")
    scale = energy(E, rng.normal(size=C.shape)) * np.abs(C).max() ** 2
    assert abs(energy(E, C)) <= 1e-12 * scale


# ------------------------------------------------------------------ surface
def test_derivatives_of_a_reproduced_polynomial_match_analytic(rng):
    coef = rng.normal(size=(3, 4, 4))
    tu, tv = open_uniform_knots(6), open_uniform_knots(5)
    C = poly_control([[(coef[k, i, j], i, j) for i in range(4) for j in range(4)] for k in range(3)], tu, tv)
    surf = BSplineSurface(C)
    uv = np.vstack([rng.uniform(0, 1, (100, 2)), [[0, 0], [1, 1], [0.5, 1.0]]])
    D = surf.derivatives(uv, 3)
    assert D.shape == (4, 4, len(uv), 3)
    for a in range(4):
        for b in range(4):
            if a + b > 3:
                assert np.all(D[a, b] == 0.0)
                continue
            ref = np.column_stack([eval_poly(coef[k], uv, a, b) for k in range(3)])
            np.testing.assert_allclose(D[a, b], ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    np.testing.assert_allclose(surf.evaluate(uv), D[0, 0], rtol=0, atol=1e-13)
    n = surf.normals(uv)
    cr = np.cross(D[1, 0], D[0, 1])
    np.testing.assert_allclose(n, cr / np.linalg.norm(cr, axis=1, keepdims=True), atol=1e-12)


def test_grid_faces_follow_the_surface_normal():
    tu = open_uniform_knots(4)
    C = np.zeros((4, 4, 3))
    C[..., 0] = greville(tu)[:, None]
    C[..., 1] = greville(tu)[None, :]  # S = (u, v, 0): normal +z
    V, F, uv = BSplineSurface(C).grid(5)
    assert V.shape == (25, 3) and F.shape == (32, 3) and F.dtype == np.int32
    np.testing.assert_allclose(V[:, :2], uv, atol=1e-14)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.all(fn[:, 2] > 0)
    np.testing.assert_array_equal(np.sort(np.unique(grid_faces(3, 4))), np.arange(12))


def test_surface_rejects_bad_control_shape():
    with pytest.raises(FitError, match=r"control must be \(n_u, n_v, 3\)"):
        BSplineSurface(np.zeros((4, 4, 2)))


def test_collocation_normal_is_the_band_of_the_weighted_normal_matrix(rng):
    """``A^T W A`` in band storage, knot cell by knot cell, equals the sparse
    product for no weights, positive weights and 0/1 weights that leave whole
    knot cells without weight (a held-out copy: those cells are skipped)."""
    fitter = BSplineFitter(9, 7, 3)
    uv = rng.uniform(0, 1, (3000, 2))
    colloc = Collocation(uv, fitter.knots_u, fitter.knots_v)
    A = design_matrix(uv, fitter.knots_u, fitter.knots_v)
    corner = ((uv[:, 0] < 0.3) & (uv[:, 1] < 0.4)).astype(float)
    cell = np.floor(uv * [6, 4]).astype(int)  # the knot cells (6 x 4 spans)
    corner[np.flatnonzero((cell == [5, 3]).all(axis=1))[0]] = 1.0  # alone in its cell, first of it
    corner[np.flatnonzero((cell == [5, 0]).all(axis=1))[-1]] = 1.0  # alone in its cell, last of it
    for w in (None, rng.uniform(0.1, 2.0, uv.shape[0]), corner):
        W = np.ones(uv.shape[0]) if w is None else w
        expected = fitter.to_banded((A.T @ A.multiply(W[:, None])).tocsr())
        np.testing.assert_allclose(colloc.normal(w), expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(colloc.rhs(uv, w), A.T @ (uv * W[:, None]), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------- fit
def random_bicubic(rng):
    return rng.normal(size=(3, 4, 4))


def test_fit_reproduces_a_bicubic_polynomial_exactly_with_gamma_zero(rng):
    coef = random_bicubic(rng)
    uv = rng.uniform(0, 1, (1500, 2))
    P = np.column_stack([eval_poly(coef[k], uv) for k in range(3)])
    surf, rep = BSplineFitter(6, 5, 3).fit(uv, P, gamma=0.0)
    test_uv = np.vstack([rng.uniform(0, 1, (400, 2)), [[0, 0], [1, 0], [0, 1], [1, 1]]])
    ref = np.column_stack([eval_poly(coef[k], test_uv) for k in range(3)])
    np.testing.assert_allclose(surf.evaluate(test_uv), ref, rtol=0, atol=1e-9)
    assert surf.shape == (6, 5)
    assert rep.n_points == 1500
    assert rep.eps_B < 1e-10 and rep.rms < 1e-10
    assert rep.zero_weakness == 0
    assert 0 < rep.rcond <= 1


@pytest.mark.parametrize("kind, max_power", [("thin_plate", 1), ("third", 2), ("membrane", 0)])
def test_fit_with_tension_reproduces_its_null_space(kind, max_power, rng):
    """Data in the tension's null space (a plane for thin plate, a quadric for
    'third', a constant for membrane) is fitted exactly even with a large gamma."""
    coef = np.zeros((3, 4, 4))
    for i in range(max_power + 1):
        for j in range(max_power + 1 - i):
            coef[:, i, j] = rng.normal(size=3) * 5
    uv = rng.uniform(0, 1, (800, 2))
    P = np.column_stack([eval_poly(coef[k], uv) for k in range(3)])
    surf, rep = BSplineFitter(8, 8, 3, kind).fit(uv, P, gamma=10.0)
    test_uv = rng.uniform(0, 1, (300, 2))
    ref = np.column_stack([eval_poly(coef[k], test_uv) for k in range(3)])
    np.testing.assert_allclose(surf.evaluate(test_uv), ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    assert rep.eps_B < 1e-9 * max(1.0, np.abs(P).max())


def test_fit_with_tension_smooths_a_non_null_surface(rng):
    """Control: the same big gamma does change a surface outside the null space."""
    uv = rng.uniform(0, 1, (800, 2))
    P = np.column_stack([uv, uv[:, 0] ** 2])
    _, rep0 = BSplineFitter(8, 8).fit(uv, P, gamma=0.0)
    _, rep1 = BSplineFitter(8, 8).fit(uv, P, gamma=10.0)
    assert rep0.eps_B < 1e-10 < 1e-3 < rep1.eps_B


def test_weights_equal_repeated_points(rng):
    uv = rng.uniform(0, 1, (300, 2))
    P = np.column_stack([uv, np.sin(3 * uv[:, 0]) * np.cos(2 * uv[:, 1])]) + rng.normal(0, 0.01, (300, 3))
    w = np.ones(300)
    w[:100] = 2.0
    fitter = BSplineFitter(6, 6)
    s_w, _ = fitter.fit(uv, P, 1e-3, weights=w)
    s_d, _ = fitter.fit(np.vstack([uv, uv[:100]]), np.vstack([P, P[:100]]), 1e-3)
    np.testing.assert_allclose(s_w.control, s_d.control, rtol=0, atol=1e-10)


def hole_data(rng, m=6000, radius=0.3):
    uv = rng.uniform(0, 1, (3 * m, 2))
    uv = uv[np.linalg.norm(uv - 0.5, axis=1) > radius][:m]
    P = np.column_stack([uv, 0.1 * uv[:, 0] * uv[:, 1]])
    return uv, P


def count_unsupported(uv, knots_u, knots_v, degree=3):
    """Control points whose open support (t_j, t_j+p+1) x (t_k, t_k+p+1) holds no point."""
    nu, nv = len(knots_u) - degree - 1, len(knots_v) - degree - 1
    count = 0
    for j in range(nu):
        inu = (uv[:, 0] > knots_u[j]) & (uv[:, 0] < knots_u[j + degree + 1])
        for k in range(nv):
            inv = (uv[:, 1] > knots_v[k]) & (uv[:, 1] < knots_v[k + degree + 1])
            count += not np.any(inu & inv)
    return count


def test_zero_weakness_counts_control_points_without_data(rng):
    uv, P = hole_data(rng)
    fitter = BSplineFitter(16, 16)
    expected = count_unsupported(uv, fitter.knots_u, fitter.knots_v)
    assert expected > 0  # the hole is wider than a control point's support
    surf, rep = fitter.fit(uv, P, gamma=1e-3)
    assert rep.zero_weakness == expected
    # tension bridges the hole: the plane-like data continues smoothly across it
    c = np.array([[0.5, 0.5], [0.4, 0.6]])
    ref = np.column_stack([c, 0.1 * c[:, 0] * c[:, 1]])
    np.testing.assert_allclose(surf.evaluate(c), ref, atol=1e-3)


def test_fit_gamma_zero_over_a_hole_raises(rng):
    uv, P = hole_data(rng)
    with pytest.raises(FitError, match="no data in their support and gamma = 0"):
        BSplineFitter(16, 16).fit(uv, P, gamma=0.0)


def test_fit_errors(rng):
    fitter = BSplineFitter(6, 6)
    uv = rng.uniform(0, 1, (100, 2))
    P = np.column_stack([uv, uv[:, 0]])
    with pytest.raises(FitError, match="no points to fit"):
        fitter.fit(np.zeros((0, 2)), np.zeros((0, 3)))
    with pytest.raises(FitError, match="30 points cannot determine 6x6 = 36 control points with gamma = 0"):
        fitter.fit(uv[:30], P[:30], gamma=0.0)
    fitter.fit(uv[:30], P[:30], gamma=1e-3)  # tension makes the same data enough
    bad = P.copy()
    bad[7, 2] = np.nan
    with pytest.raises(FitError, match="NaN or inf"):
        fitter.fit(uv, bad)
    bad_uv = uv.copy()
    bad_uv[3, 0] = np.inf
    with pytest.raises(FitError, match="NaN or inf"):
        fitter.fit(bad_uv, P)
    with pytest.raises(FitError, match="same m"):
        fitter.fit(uv, P[:-1])
    with pytest.raises(FitError, match=r"uv must be \(m, 2\)"):
        fitter.fit(np.column_stack([uv, uv[:, 0]]), P)
    with pytest.raises(FitError, match="gamma must be >= 0"):
        fitter.fit(uv, P, gamma=-1e-3)
    with pytest.raises(FitError, match="weights"):
        fitter.fit(uv, P, weights=-np.ones(100))
    with pytest.raises(FitError, match="weights"):
        fitter.fit(uv, P, weights=np.ones(99))


def test_fit_and_foot_points_do_not_modify_inputs(rng):
    uv = rng.uniform(0, 1, (500, 2))
    P = np.column_stack([uv, np.sin(uv[:, 0])])
    w = rng.uniform(0.5, 1.5, 500)
    uv_k, P_k, w_k = uv.copy(), P.copy(), w.copy()
    surf, _ = BSplineFitter(6, 6).fit(uv, P, 1e-3, weights=w)
    ctrl = surf.control.copy()
    uv0 = np.clip(uv + 0.1, 0, 1.3)  # some out of range: clamped internally, not in place
    uv0_k = uv0.copy()
    Q = P + 0.2
    Q_k = Q.copy()
    foot_points(surf, Q, uv0)
    for a, b in [(uv, uv_k), (P, P_k), (w, w_k), (uv0, uv0_k), (Q, Q_k), (surf.control, ctrl)]:
        np.testing.assert_array_equal(a, b)


# -------------------------------------------------------------- foot points
R_CYL, L_CYL, SPAN = 50.0, 120.0, np.radians(100.0)


def cylinder(uv, h=0.0):
    """Analytic cylinder patch (radius 50, axis y) and points offset by h along its outward normal."""
    th = (uv[:, 1] - 0.5) * SPAN
    n = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
    p = R_CYL * n
    p[:, 1] = L_CYL * (uv[:, 0] - 0.5)
    return p + np.asarray(h).reshape(-1, 1) * n, n


@pytest.fixture(scope="module")
def cylinder_surface():
    """16x16 B-spline fitted (gamma 0) to a dense 120x120 grid on the cylinder
    patch, and the max distance of that surface from the true cylinder."""
    t = np.linspace(0, 1, 120)
    uv = np.column_stack([a.ravel() for a in np.meshgrid(t, t, indexing="ij")])
    surf, _ = BSplineFitter(16, 16).fit(uv, cylinder(uv)[0], gamma=0.0)
    check = np.random.default_rng(5).uniform(0, 1, (20000, 2))
    S = surf.evaluate(check)
    approx = float(np.abs(np.hypot(S[:, 0], S[:, 2]) - R_CYL).max())
    return surf, approx


def test_foot_points_recover_heights_along_the_surface_normal(cylinder_surface, rng):
    surf, _ = cylinder_surface
    uv = rng.uniform(0.03, 0.97, (2000, 2))
    h = rng.uniform(-3.0, 3.0, 2000)
    p = surf.evaluate(uv) + h[:, None] * surf.normals(uv)
    uv0 = uv + rng.uniform(-0.02, 0.02, uv.shape)
    fp = foot_points(surf, p, uv0)
    assert fp.converged.all()
    signed = np.einsum("ij,ij->i", p - fp.points, fp.normals)
    np.testing.assert_allclose(signed, h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fp.distance, np.abs(h), rtol=0, atol=1e-6)
    np.testing.assert_allclose(fp.uv, uv, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fp.points, surf.evaluate(fp.uv), atol=1e-12)


def test_foot_points_recover_heights_over_the_true_cylinder(cylinder_surface, rng):
    surf, approx = cylinder_surface
    assert approx < 1e-4  # the 16x16 fit is that close to the cylinder
    uv = rng.uniform(0.03, 0.97, (2000, 2))
    h = rng.uniform(-3.0, 3.0, 2000)
    p, n_true = cylinder(uv, h)
    fp = foot_points(surf, p, uv)
    assert fp.converged.all()
    # the fitted normal points into the cylinder here (S_u x S_v): orient by the truth
    orient = np.sign(np.einsum("ij,ij->i", fp.normals, n_true))
    signed = orient * np.einsum("ij,ij->i", p - fp.points, fp.normals)
    np.testing.assert_allclose(signed, h, rtol=0, atol=approx + 1e-6)


def brute_force_foot(surf, p, n_grid=301):
    """Dense sampling of [0, 1]^2, then a bounded quasi-Newton refinement."""
    t = np.linspace(0, 1, n_grid)
    grid = np.column_stack([a.ravel() for a in np.meshgrid(t, t, indexing="ij")])
    S = surf.evaluate(grid)
    out = np.zeros((len(p), 2))
    dist = np.zeros(len(p))
    for i, q in enumerate(p):
        x0 = grid[np.argmin(((S - q) ** 2).sum(axis=1))]

        def f(x, q=q):
            D = surf.derivatives(x[None], 1)
            r = D[0, 0, 0] - q
            return 0.5 * r @ r, np.array([r @ D[1, 0, 0], r @ D[0, 1, 0]])

        res = scipy.optimize.minimize(f, x0, jac=True, method="L-BFGS-B", bounds=[(0, 1), (0, 1)],
                                      options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500})
        out[i] = res.x
        dist[i] = np.linalg.norm(surf.evaluate(res.x[None])[0] - q)
    return out, dist


def test_foot_points_match_brute_force_reference(cylinder_surface, rng):
    surf, _ = cylinder_surface
    uv = rng.uniform(0.0, 1.0, (60, 2))
    p = cylinder(uv, rng.uniform(-4, 4, 60))[0] + rng.normal(0, 1.0, (60, 3))
    fp = foot_points(surf, p, np.clip(uv + rng.normal(0, 0.05, uv.shape), 0, 1))
    ref_uv, ref_d = brute_force_foot(surf, p)
    assert fp.converged.all()
    np.testing.assert_allclose(fp.distance, ref_d, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fp.uv, ref_uv, rtol=0, atol=1e-5)


def test_foot_points_beyond_the_boundary_converge_clamped(cylinder_surface, rng):
    surf, _ = cylinder_surface
    m = 30
    v = rng.uniform(0.1, 0.9, m)
    u = rng.uniform(0.1, 0.9, m)
    # beyond u = 1 (past the end of the axis), beyond v = 0 (round the side), beyond both
    uv_out = np.vstack([np.column_stack([rng.uniform(1.03, 1.2, m), v]),
                        np.column_stack([u, rng.uniform(-0.2, -0.03, m)]),
                        np.column_stack([rng.uniform(1.03, 1.2, m), rng.uniform(1.03, 1.2, m)])])
    p = cylinder(uv_out, rng.uniform(-2, 2, 3 * m))[0]
    fp = foot_points(surf, p, uv_out)  # the start is clamped to the domain
    assert fp.converged.all()
    assert np.all(fp.uv[:m, 0] == 1.0) and np.all((fp.uv[:m, 1] > 0) & (fp.uv[:m, 1] < 1))
    assert np.all(fp.uv[m:2 * m, 1] == 0.0) and np.all((fp.uv[m:2 * m, 0] > 0) & (fp.uv[m:2 * m, 0] < 1))
    assert np.all(fp.uv[2 * m:] == 1.0)
    ref_uv, ref_d = brute_force_foot(surf, p)
    np.testing.assert_allclose(fp.distance, ref_d, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fp.uv, ref_uv, rtol=0, atol=1e-5)


def test_foot_points_rejects_mismatched_start(cylinder_surface):
    surf, _ = cylinder_surface
    with pytest.raises(FitError, match=r"uv0 must be \(3, 2\)"):
        foot_points(surf, np.zeros((3, 3)), np.zeros((2, 2)))


@pytest.mark.parametrize("where", ["diagonal", "off_diagonal", "rhs"])
def test_solve_banded_refuses_values_that_are_not_finite(where, rng):
    """The banded solve skips scipy's finiteness scans; a NaN anywhere in the
    system or the right-hand side still ends in a FitError, not in NaN
    control points handed on."""
    fitter = BSplineFitter(8, 8)
    uv = rng.uniform(0, 1, (2000, 2))
    colloc = Collocation(uv, fitter.knots_u, fitter.knots_v)
    ab = colloc.normal() + 1e-3 * fitter.to_banded(fitter.E)
    rhs = colloc.rhs(np.column_stack([uv, uv[:, 0] * uv[:, 1]]))
    fitter.solve_banded(ab, rhs)  # finite: solved
    if where == "rhs":
        rhs[5, 1] = np.nan
    else:
        ab[fitter.bandwidth if where == "diagonal" else fitter.bandwidth - 1, 20] = np.nan
    with pytest.raises(FitError, match="NaN or infinite|not finite"):
        fitter.solve_banded(ab, rhs)

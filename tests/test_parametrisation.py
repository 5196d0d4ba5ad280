"""Tests for meshfilters.core.parametrisation (paper Sec. 3.2): the user's
three-point frame, the automatic frame around a coarse relief, and the
plane + base-surface parametrisation."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshfilters.core.parametrisation import (
    PlaneFrame,
    fit_plane,
    frame_all,
    frame_around,
    frame_from_three_points,
    parametrise,
)
from meshfilters.errors import FitError


def corners(frame):
    return frame.lift(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))


def same_point_set(a, b, atol=1e-9):
    a, b = np.asarray(a), np.asarray(b)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return a.shape == b.shape and np.all(d.min(axis=1) < atol) and np.all(d.min(axis=0) < atol)


def assert_orthonormal(frame):
    B = np.vstack([frame.e1, frame.e2, frame.normal])
    np.testing.assert_allclose(B @ B.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(frame.e1, frame.e2), frame.normal, atol=1e-12)


# ------------------------------------------------------------ three points
def test_frame_from_three_points_sides_and_projection():
    R = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    o = np.array([3.0, -2.0, 7.0])
    # in the rotated plane: side of length 40 along x, third point 25 up (and 11 along)
    p = o + np.array([[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [11.0, 25.0, 0.0]]) @ R.T
    f = frame_from_three_points(p)
    assert_orthonormal(f)
    np.testing.assert_allclose(f.size, [40.0, 25.0], rtol=1e-12)
    np.testing.assert_allclose(f.origin, p[0], atol=1e-12)
    np.testing.assert_allclose(f.e1, R[:, 0], atol=1e-12)
    np.testing.assert_allclose(f.e2, R[:, 1], atol=1e-12)
    np.testing.assert_allclose(f.project(p), [[0, 0], [1, 0], [11 / 40, 1]], atol=1e-12)
    # plane_coords: a point 2 above the plane
    q = o + np.array([20.0, 5.0, 2.0]) @ R.T
    np.testing.assert_allclose(f.plane_coords(q[None]), [[20.0, 5.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(f.lift(f.project(p)), p, atol=1e-12)


def test_frame_from_three_points_orientation_follows_the_normal_hint():
    p = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [2.0, 6.0, 0.0]])
    up = frame_from_three_points(p, normal_hint=np.array([0.0, 0.3, 1.0]))
    down = frame_from_three_points(p, normal_hint=np.array([0.0, 0.3, -1.0]))
    np.testing.assert_allclose(up.normal, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(down.normal, [0, 0, -1], atol=1e-12)
    for f in (up, down):
        assert_orthonormal(f)
        np.testing.assert_allclose(f.size, [10.0, 6.0], rtol=1e-12)
        assert f.project(p[2:3])[0, 1] == pytest.approx(1.0)  # e2 still towards the third point
    # the same rectangle, walked from the other end of the side
    assert same_point_set(corners(up), corners(down))
    np.testing.assert_allclose(down.project(p[:2]), [[1, 0], [0, 0]], atol=1e-12)


@pytest.mark.parametrize("pts, msg", [
    ([[0, 0, 0], [1, 1, 1], [3, 3, 3]], "collinear"),
    ([[1, 2, 3], [1, 2, 3], [0, 5, 0]], "zero length"),
])
def test_frame_from_three_points_degenerate_raises(pts, msg):
    with pytest.raises(FitError, match=msg):
        frame_from_three_points(np.array(pts, dtype=np.float64))


def test_frame_from_three_points_needs_three_points():
    with pytest.raises(FitError, match=r"three points are needed.*\(2, 3\)"):
        frame_from_three_points(np.zeros((2, 3)))


# ----------------------------------------------------------- automatic frame
def test_fit_plane_orients_normal_and_requires_three_points(rng):
    xy = rng.uniform(-10, 10, (200, 2))
    P = np.column_stack([xy, 0.1 * xy[:, 0] + 5.0])
    c, ax = fit_plane(P, normal_hint=np.array([0.0, 0.0, -1.0]))
    n = np.array([-0.1, 0.0, 1.0]) / np.sqrt(1.01)
    np.testing.assert_allclose(ax[2], -n, atol=1e-12)
    np.testing.assert_allclose(ax @ ax.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(c, P.mean(axis=0))
    with pytest.raises(FitError, match="at least 3 points"):
        fit_plane(P[:2])


@pytest.mark.parametrize("margin", [0.0, 1 / 3, 0.5])
def test_frame_around_margin_arithmetic(margin, rng):
    # background: the z = 0 plane
    bg = np.column_stack([rng.uniform(-50, 80, (2000, 2)), np.zeros(2000)])
    # relief: a regular 31 x 11 grid over a 30 x 10 rectangle (principal axes exactly x, y)
    gx, gy = np.meshgrid(np.linspace(10, 40, 31), np.linspace(5, 15, 11))
    rel = np.column_stack([gx.ravel(), gy.ravel(), rng.uniform(0, 1, gx.size)])
    f = frame_around(bg, rel, margin, normal_hint=np.array([0.0, 0.0, 1.0]))
    assert_orthonormal(f)
    np.testing.assert_allclose(f.normal, [0, 0, 1], atol=1e-12)
    diam = np.hypot(30.0, 10.0)
    np.testing.assert_allclose(f.size, [30 + 2 * margin * diam, 10 + 2 * margin * diam], rtol=1e-9)
    # the rectangle is the relief's box grown by margin * diameter on every side
    grown = [[10 - margin * diam, 5 - margin * diam], [40 + margin * diam, 5 - margin * diam],
             [40 + margin * diam, 15 + margin * diam], [10 - margin * diam, 15 + margin * diam]]
    assert same_point_set(corners(f)[:, :2], grown, atol=1e-7)
    np.testing.assert_allclose(corners(f)[:, 2], 0.0, atol=1e-12)
    uv = f.project(rel)
    frac = margin * diam / f.size
    np.testing.assert_allclose(uv.min(axis=0), frac, atol=1e-9)
    np.testing.assert_allclose(uv.max(axis=0), 1 - frac, atol=1e-9)


def test_frame_around_needs_relief_points():
    bg = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float64)
    with pytest.raises(FitError, match="relief region has 2 vertices"):
        frame_around(bg, bg[:2], 0.4)


def test_frame_all_covers_every_point(rng):
    R = Rotation.from_euler("zyx", [30, 10, -5], degrees=True).as_matrix()
    P = np.column_stack([rng.uniform(0, 60, 500), rng.uniform(0, 20, 500), rng.normal(0, 0.1, 500)]) @ R.T
    f = frame_all(P, normal_hint=R[:, 2])
    uv = f.project(P)
    assert np.all((uv >= 0) & (uv <= 1))
    # and hugs it: at most a small pad on each side
    assert np.all(uv.min(axis=0) < 0.05) and np.all(uv.max(axis=0) > 0.95)
    np.testing.assert_allclose(uv.min(axis=0), 1 - uv.max(axis=0), atol=1e-9)  # the same pad on both sides
    assert f.normal @ R[:, 2] > 0.999


# ----------------------------------------------------------- parametrise
def test_parametrise_on_a_plane_is_the_affine_map(rng):
    R = Rotation.from_euler("xyz", [12, -7, 33], degrees=True).as_matrix()
    origin = np.array([5.0, -3.0, 2.0])
    frame = PlaneFrame(origin, R[:, 0], R[:, 1], R[:, 2], np.array([50.0, 30.0]))
    ab = rng.uniform(-0.2, 1.2, (4000, 2))  # some outside the rectangle
    P = origin + (ab[:, :1] * 50.0) * R[:, 0] + (ab[:, 1:] * 30.0) * R[:, 1]
    P_keep = P.copy()
    par = parametrise(P, frame)
    np.testing.assert_array_equal(P, P_keep)
    inside = np.all((ab >= 0) & (ab <= 1), axis=1)
    np.testing.assert_array_equal(par.patch, inside)
    np.testing.assert_allclose(par.uv[inside], ab[inside], rtol=0, atol=1e-9)
    np.testing.assert_allclose(par.uv[~inside], np.clip(ab[~inside], 0, 1), rtol=0, atol=1e-9)
    assert par.rms[0] < 1e-9


def cylinder_patch(rng, n=20000, radius=50.0, span_deg=100.0, length=120.0):
    th = np.radians(rng.uniform(-span_deg / 2, span_deg / 2, n))
    y = rng.uniform(-length / 2, length / 2, n)
    return np.column_stack([radius * np.sin(th), y, radius * np.cos(th)]), th, y


def test_parametrise_on_a_cylinder_improves_on_the_plane(rng):
    P, th, y = cylinder_patch(rng)
    frame = frame_all(P, normal_hint=np.array([0.0, 0.0, 1.0]))
    par = parametrise(P, frame, max_rounds=4)
    rms = np.asarray(par.rms)
    assert 2 <= len(rms) <= 5 and par.rounds <= 4
    # round 0 is the plane: RMS of the plane heights about their mean
    h = frame.plane_coords(P)[:, 2]
    assert rms[0] == pytest.approx(np.sqrt(np.mean((h - h.mean()) ** 2)), rel=1e-12)
    assert np.all(np.diff(rms) < 0)
    assert rms[-1] < 0.1 * rms[0]
    assert par.patch.all()
    assert np.all((par.uv >= 0) & (par.uv <= 1))
    # the parameters keep the surface's order: u or v follows the angle, the other the axis
    c_th = [abs(np.corrcoef(par.uv[:, k], th)[0, 1]) for k in range(2)]
    c_y = [abs(np.corrcoef(par.uv[:, k], y)[0, 1]) for k in range(2)]
    assert max(c_th) > 0.999 and max(c_y) > 0.999 and np.argmax(c_th) != np.argmax(c_y)


def test_parametrise_fit_mask_and_too_few_points(rng):
    P, _, _ = cylinder_patch(rng, n=3000)
    frame = frame_all(P, normal_hint=np.array([0.0, 0.0, 1.0]))
    mask = np.zeros(len(P), dtype=bool)
    mask[:10] = True
    with pytest.raises(FitError, match="only 10 background points inside the rectangle; at least 16"):
        parametrise(P, frame, fit_mask=mask)
    # points outside the fit mask are still parametrised
    mask[:] = P[:, 0] > -20  # leave out one side of the patch from the base fit
    par = parametrise(P, frame, fit_mask=mask)
    assert np.all(np.isfinite(par.uv)) and np.all((par.uv >= 0) & (par.uv <= 1))
    assert par.patch[mask].all()
    assert par.patch[~mask].mean() > 0.9  # the base surface, extrapolated, still covers most of that side

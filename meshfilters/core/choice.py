"""The background's tension, tension weight and control net, chosen per scan
by how well each candidate predicts background it was not given.

The paper chose gamma and the net by hand from ground-truth tests (its Fig. 3:
eps_I, the error under a known ignore area, over gamma and nets).  No scan
comes with that truth, but every scan has background outside the relief:
hide the background beside the ignore area in copies of it moved by
:data:`SHIFT_SHARE` of its extent, fit each candidate to the rest, and
measure the hidden points' mean absolute residual along the surface normal.
What predicts held-out background best, under a gap of the ignore area's
shape on the same part of the surface, is what is kept (where the ignore
area covers so much that no copy lies on enough background, the field
nearest its centre is hidden instead, :data:`INNER_SHARE`).  Every
candidate is scored on the same hidden points and so the same noise; a bias b
raises the mean |noise + b| by about b^2 / (2 sigma) sqrt(2 / pi) while it is
small against the noise sigma and by about |b| beyond, so the ranking follows
the bias, and a few badly predicted points weigh less than in a squared error.

Each candidate costs one banded Cholesky solve: per net the normal equations
of all the points are assembled once, and a held-out copy only subtracts its
own points' share; finer nets try only the settings that did best on the
coarsest (:data:`FINER_NET_SETTINGS`); the final fit on every point is then
one ordinary fit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import FitError
from .bspline import REFERENCE_POINTS, BSplineSurface, Collocation
from .neighbours import fixed_subset
from .threads import each_item, one_blas_thread

#: Candidates: the paper's thin plate and the third derivative, which
#: continues a curvature under a gap where the thin plate flattens it, each
#: over its own decades of gamma (the issue's 1e-5 to 1e-1, and 1e-6); square
#: nets of 16 to 32 (why not 8 or 12: the README).  The thin plate stops at
#: 1e-2: at 1e-1 it pulls every curved field flat (eps_B 0.009-0.15 mm on the
#: benchmark's cylinder, dome and tray, where the noise is 0.08), and on a
#: flat one the third derivative's 1e-1 bridges with less error.  The third
#: derivative starts at 1e-6: a tray's flat floor between turned-up edges is
#: bridged best there (a 50 mm figure's eps_I 0.0132 -> 0.0080 mm), and the
#: held-out copies find it.
GAMMA_CANDIDATES = {"thin_plate": (1e-5, 1e-4, 1e-3, 1e-2), "third": (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)}
TENSION_CANDIDATES = tuple(GAMMA_CANDIDATES)
NET_CANDIDATES = (16, 24, 32)

#: The (tension, gamma) pairs tried on each net, in :data:`GAMMA_CANDIDATES`' order.
CANDIDATES = tuple((tension, gamma) for tension, gammas in GAMMA_CANDIDATES.items() for gamma in gammas)

#: The ignore area is drawn on a grid of this many cells per direction of the
#: (u, v) square (1.5 mm cells on a 100 mm patch), grown by one cell so that
#: its samples make one area.
FOOTPRINT_CELLS = 64

#: A held-out copy is the ignore area's footprint moved by SHIFT_SHARE of its
#: extent along +u, -u, +v and -v.  It hides the background beside the real
#: gap, on the same part of the surface (its curvature, its distance from the
#: patch's border); with the ignore area it makes a gap about 1.5 x as wide
#: (plus the footprint's one-cell growth: 1.75 x for a band 8 cells wide).
#: Copies laid apart from the ignore area at its exact size (the earlier rule)
#: had to go where there was room: beside a tray's lettering band that is the
#: turned-up rims, where the thin plate at 1e-4 predicted best, though the real
#: gap on the flat floor needed the third derivative at 1e-6 (seeded, 100k
#: vertices: eps_I 0.0091 against 0.0057 mm).  Shifts of 0.35 and 0.75 chose
#: worse on that tray (0.0133 and 0.0108 mm on some seeds).  The footprint
#: moves as one: of an ignore area in parts far apart (two reliefs) a copy may
#: fall on the other part or off the patch, and then hides less.
#:
#: A copy is kept where it hides at least MIN_HELD_SHARE of the ignore area's
#: point count (a copy wholly on data hides about half of it, so: at least
#: half the copy on data; one pushed off the patch judges extrapolation, not
#: bridging), at least MIN_HELD_OUT points (a mean over fewer is noise-bound:
#: 200 points of sigma noise give the mean |residual| to about 5 %), and fewer
#: points than it leaves.
SHIFT_SHARE = 0.5
MIN_HELD_SHARE = 0.25
MIN_HELD_OUT = 200

#: Where no moved copy hides enough (an ignore area covering most of the
#: patch: on a coin the bust, legend and rim leave a ring of field, all of it
#: within a cell of the footprint), the INNER_SHARE of fitted points nearest
#: the ignore area's centre are held out instead: the gap then widens into
#: the field on the side the real gap is bridged from, and the candidates
#: predict those points from the field beyond.  A quarter: enough points that
#: the noise averages out, three quarters left to fit.  With the paper's
#: setting in its place a coin whose field is a 1.5 mm bowl was bridged
#: flatter than it is (heights 0.08 mm low under a 15 mm bust, IoU 0.83 where
#: the exact-background oracle gives 0.955).  The points are the nearest to
#: the ignore area's centroid in (u, v): of an ignore area in parts far apart
#: that is the field between them, not beside each.
INNER_SHARE = 0.25

#: The choice is made on at most this many fitted points (a fixed random
#: subset): the paper's fit size, for which gamma is defined.
CHOICE_POINTS = REFERENCE_POINTS

#: Where the best candidate's setting (tension and gamma) on a finer net
#: predicts the held-out background as well, its excess error within TIE_SE
#: standard errors of the point-by-point difference over the same hidden
#: points, the finest such net is kept.  The copies cannot tell the two
#: apart, and a net too coarse for the background shows at them only
#: through the noise (nets of 8 and 12, once candidates, chose 8 x 8 on the
#: cylinder's lettering: eps_I 0.0027 -> 0.0085 mm), while a finer net's
#: freedom under the gap is held by the same gamma.  On the tray's lettering
#: (seed 1, seeded coarse region) the 16 x 16 net beat 32 x 32 by 0.3
#: standard errors (0.033 % of the error): eps_I 0.0086 against 0.0061 mm.
TIE_SE = 1.0

#: Every (tension, gamma) pair is tried on the coarsest net, and on each finer
#: net only the FINER_NET_SETTINGS pairs that predicted best on it: a finer net
#: costs up to 4 x as much a solve (32 x 32: 1.1 ms a Cholesky factorisation,
#: 40 of them a choice), and its best pair is the coarsest net's.  Measured on
#: 55 choices (bench_background's eleven scans at 100k vertices, seeds 0-2,
#: and with isotropic noise at seed 0 and at 60k seed 1): each net's best pair
#: was the 16 x 16 net's best in 54 and its second in one (the bottle's label,
#: seed 2); three leave a margin.
FINER_NET_SETTINGS = 3


@dataclass(frozen=True)
class FitChoice:
    """The kept candidate (``tension``, ``gamma``, ``net`` points per
    direction), its held-out mean absolute residual ``held_out_error`` and that of the
    paper's defaults (``paper_error``: 16 x 16, gamma 1e-3, thin plate), in the
    scan's units; ``held_out`` masks used (the moved copies, or 1 for the
    field nearest the ignore area's centre where no copy could be judged:
    :func:`held_out_masks`), ``points`` the choice was made on,
    ``seconds``; ``table``: (tension, gamma, net, error) of every candidate tried
    (:data:`FINER_NET_SETTINGS`) that could be solved."""

    tension: str
    gamma: float
    net: int
    held_out_error: float
    paper_error: float
    held_out: int
    points: int
    seconds: float
    table: tuple


def _cells(uv: np.ndarray) -> np.ndarray:
    """(m, 2) int: the footprint grid cell of each parameter pair."""
    return np.clip((uv * FOOTPRINT_CELLS).astype(np.int64), 0, FOOTPRINT_CELLS - 1)


def _footprint(uv: np.ndarray) -> np.ndarray:
    """(G, G) bool: the cells holding these parameters, grown by one cell."""
    from scipy.ndimage import binary_dilation

    occ = np.zeros((FOOTPRINT_CELLS, FOOTPRINT_CELLS), dtype=bool)
    ij = _cells(uv)
    occ[ij[:, 0], ij[:, 1]] = True
    return binary_dilation(occ)


def _moved(occ: np.ndarray, du: int, dv: int) -> np.ndarray:
    """``occ`` moved by (du, dv) cells; what leaves the grid is dropped."""
    G = occ.shape[0]
    out = np.zeros_like(occ)
    out[max(du, 0):G + min(du, 0), max(dv, 0):G + min(dv, 0)] = occ[max(-du, 0):G - max(du, 0),
                                                                    max(-dv, 0):G - max(dv, 0)]
    return out


def _shifted_offsets(occ: np.ndarray) -> list[tuple[int, int]]:
    """Offsets (in cells) of the copies: :data:`SHIFT_SHARE` of the footprint's extent along +-u, +-v."""
    rows, cols = np.nonzero(occ)
    su = max(1, int(round(SHIFT_SHARE * (np.ptp(rows) + 1))))
    sv = max(1, int(round(SHIFT_SHARE * (np.ptp(cols) + 1))))
    return [(su, 0), (-su, 0), (0, sv), (0, -sv)]


def _judgeable(held: np.ndarray, need: int) -> bool:
    """A held-out mask hides at least ``need`` points and fewer than it leaves."""
    return held.sum() >= need and (~held).sum() > held.sum()


def _inner(uv_fit: np.ndarray, uv_ignore: np.ndarray, density: float) -> np.ndarray:
    """(m,) bool: the fitted points nearest the ignore area's centre, :data:`INNER_SHARE`
    of them but no more than the ignore area holds at their ``density``: a gap of a
    few points is not judged by a hole over a quarter of the patch (its copies then
    hide under :data:`MIN_HELD_OUT` points, and so does this)."""
    share = min(INNER_SHARE, uv_ignore.shape[0] * density / uv_fit.shape[0])
    d = np.linalg.norm(uv_fit - uv_ignore.mean(axis=0), axis=1)
    return d <= np.quantile(d, share)


def held_out_masks(uv_fit: np.ndarray, uv_ignore: np.ndarray, density: float = 1.0) -> list[np.ndarray]:
    """Held-out copies of the ignore area (parameters ``uv_ignore`` (k, 2))
    among the fitted points (``uv_fit`` (m, 2), a share ``density`` of the
    fitted points kept): a list of (m,) bool masks, the footprint moved along
    +-u and +-v (:data:`SHIFT_SHARE`), each hiding enough points to judge by;
    where none does, the fitted points nearest the ignore area's centre
    (:func:`_inner`) if they can be judged; else empty."""
    if uv_ignore.shape[0] == 0 or uv_fit.shape[0] == 0:
        return []
    occ = _footprint(uv_ignore)
    ij = _cells(uv_fit)
    need = max(MIN_HELD_OUT, int(MIN_HELD_SHARE * uv_ignore.shape[0] * density))
    held = [_moved(occ, du, dv)[ij[:, 0], ij[:, 1]] for du, dv in _shifted_offsets(occ)]
    copies = [h for h in held if _judgeable(h, need)]
    if copies:
        return copies
    inner = _inner(uv_fit, uv_ignore, density)
    return [inner] if _judgeable(inner, MIN_HELD_OUT) else []


@lru_cache(maxsize=2 * len(NET_CANDIDATES))
def _banded_tension(net: int, tension: str) -> np.ndarray:
    from .background import shared_fitter

    fitter = shared_fitter(net, net, tension)
    return fitter.to_banded(fitter.E)


def _copy_residuals(net, A, P, normals, masks, tried) -> list[np.ndarray]:
    """Per held-out copy, the (hidden points, :data:`CANDIDATES`) absolute
    normal residuals of the candidates at indices ``tried`` on one square net
    (``A`` the :class:`Collocation` of the fitted points on it; a candidate not
    tried or that cannot be solved: inf).  The copies are judged on
    :func:`~meshfilters.core.threads.each_item`'s threads (LAPACK's banded
    solves and numpy's products release the interpreter lock): the same
    numbers on any number of threads."""
    from .background import shared_fitter

    fitter = shared_fitter(net, net, TENSION_CANDIDATES[0])
    N_all, b_all = A.normal(), A.rhs(P)

    def copy_residuals(held):
        Ah, Ph, nh = A.matrix[held], P[held], normals[held]
        N = N_all - A.normal(held)
        b = b_all - Ah.T @ Ph  # the same sums as A.rhs(P, held), over the held points only
        scale = float(P.shape[0] - held.sum()) / REFERENCE_POINTS
        out = np.full((Ph.shape[0], len(CANDIDATES)), np.inf)
        controls, solved = [], []
        for i in tried:
            tension, gamma = CANDIDATES[i]
            try:
                control, _ = fitter.solve_banded(N + gamma * scale * _banded_tension(net, tension), b)
            except FitError:
                continue
            controls.append(control.reshape(-1, 3))
            solved.append(i)
        if solved:
            S = (Ah @ np.hstack(controls)).reshape(Ph.shape[0], len(solved), 3)  # every candidate's surface at once
            out[:, solved] = np.abs(np.einsum("ik,ijk->ij", nh, Ph[:, None, :] - S))
        return out

    return each_item(copy_residuals, masks)


def _held_out_errors(residuals: list[np.ndarray]) -> np.ndarray:
    """(:data:`CANDIDATES`,) each candidate's mean over the copies of its hidden points' mean absolute residual."""
    total = np.zeros(len(CANDIDATES))
    for r in residuals:
        total = total + r.mean(axis=0)
    return total / len(residuals)


def _ties(residuals: list[np.ndarray], j: int, best: list[np.ndarray], jb: int) -> bool:
    """Whether candidate ``j`` (per-copy residuals ``residuals``) predicts the
    hidden points as well as the best (``best``, ``jb``): its excess error at
    most :data:`TIE_SE` standard errors of the point-by-point difference."""
    d = [r[:, j] - b[:, jb] for r, b in zip(residuals, best)]
    excess = sum(float(x.mean()) for x in d) / len(d)
    se = float(np.sqrt(sum(float(x.var()) / x.size for x in d))) / len(d)
    return excess <= TIE_SE * se


def choose_fit(points: np.ndarray, uv: np.ndarray, fit_mask: np.ndarray, ignore: np.ndarray) -> FitChoice | None:
    """Choose tension, gamma and net for a background fit by held-out background.

    points : (n, 3);  uv : (n, 2) in [0, 1]^2;  fit_mask : (n,) bool, the
    points the background is fitted to;  ignore : (n,) bool, the ignore area
    inside the patch (the gap the fit must bridge).
    Returns None when neither a copy of the ignore area nor the fitted points
    nearest its centre hide enough background (a sliver of background: nothing can be held
    out), or when no candidate can be solved.
    """
    t0 = time.perf_counter()
    idx = fixed_subset(np.flatnonzero(fit_mask), CHOICE_POINTS)
    uv_fit, P = np.asarray(uv[idx], dtype=np.float64), np.asarray(points[idx], dtype=np.float64)
    density = idx.size / max(int(np.count_nonzero(fit_mask)), 1)
    masks = held_out_masks(uv_fit, np.asarray(uv[ignore], dtype=np.float64), density)
    if not masks:
        return None
    from .background import PAPER_FIT

    left = P.shape[0] - max(int(h.sum()) for h in masks)
    nets = [net for net in NET_CANDIDATES if 3 * net * net <= left]  # none with far more control points than data to spare
    if not nets:
        return None
    built = sorted({PAPER_FIT.n_u, *nets})
    designs = dict(zip(built, each_item(lambda net: _collocation(uv_fit, net), built)))  # each net's, built once
    try:
        normals = _reference_normals(uv_fit, P, designs[PAPER_FIT.n_u])
    except FitError:
        return None
    with one_blas_thread():  # one limit for all the candidates' small solves, not two a solve
        residuals = _residuals_by_net(nets, designs, P, normals, masks)
    table = [(tension, gamma, net, float(err)) for net in nets
             for (tension, gamma), err in zip(CANDIDATES, _held_out_errors(residuals[net])) if np.isfinite(err)]
    if not table:
        return None
    best = min(table, key=lambda row: row[3])
    jb = CANDIDATES.index(best[:2])
    tied = [row for row in table if row[:2] == best[:2] and row[2] > best[2]
            and _ties(residuals[row[2]], jb, residuals[best[2]], jb)]
    kept = max(tied, key=lambda row: row[2], default=best)
    paper_row = (PAPER_FIT.tension, PAPER_FIT.gamma, PAPER_FIT.n_u)
    paper = next((row[3] for row in table if row[:3] == paper_row), float("nan"))
    return FitChoice(kept[0], kept[1], kept[2], kept[3], paper, len(masks), int(P.shape[0]),
                     time.perf_counter() - t0, tuple(table))


def _residuals_by_net(nets, designs, P, normals, masks) -> dict:
    """Per net, :func:`_copy_residuals`: every candidate on the coarsest net,
    the :data:`FINER_NET_SETTINGS` best of them on each finer one (every
    candidate where fewer than that could be solved on the coarsest)."""
    everything = range(len(CANDIDATES))
    residuals = {nets[0]: _copy_residuals(nets[0], designs[nets[0]], P, normals, masks, everything)}
    err = _held_out_errors(residuals[nets[0]])
    solved = np.flatnonzero(np.isfinite(err))
    best = solved[np.argsort(err[solved], kind="stable")[:FINER_NET_SETTINGS]]
    tried = sorted(int(i) for i in best) if best.size == FINER_NET_SETTINGS else list(everything)
    for net in nets[1:]:
        residuals[net] = _copy_residuals(net, designs[net], P, normals, masks, tried)
    return residuals


def _collocation(uv: np.ndarray, net: int) -> Collocation:
    """The :class:`Collocation` of these parameters on the square ``net``."""
    from .background import shared_fitter

    fitter = shared_fitter(net, net, TENSION_CANDIDATES[0])
    return Collocation(uv, fitter.knots_u, fitter.knots_v)


def _reference_normals(uv: np.ndarray, points: np.ndarray, design: Collocation) -> np.ndarray:
    """(m, 3) normals of the paper's default fit of these points (``design``
    their :class:`Collocation` on its net): the direction every candidate's
    residuals are measured along (the candidates' own normals differ from it
    by far less than a degree)."""
    from .background import PAPER_FIT, shared_fitter

    o = PAPER_FIT
    fitter = shared_fitter(o.n_u, o.n_v, o.tension)
    surface: BSplineSurface = fitter.fit(uv, points, o.gamma, design=design, measure=False)[0]
    return surface.normals(uv)

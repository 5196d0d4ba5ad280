"""Ground-truth study of the tension weight and the control net (paper Sec. 3.3, Fig. 3).

A synthetic background with an irregular 'ignore area' (:func:`make_background_test`,
the paper's Fig. 2(a) test) is parametrised once (Sec. 3.2: the least-squares plane
of all the data, then the 4x4 base surface), and for every control net
``n x n`` and tension weight ``gamma`` a bicubic B-spline minimising (Eq. 2, its
data term scaled by 60000/m)::

    (60000 / m) * sum_i |S(u_i, v_i) - p_i|^2 + gamma * int S_uu^2 + 2 S_uv^2 + S_vv^2 du dv

is fitted to the m points outside the ignore area.  The factor 60000/m (README,
"Units and scale of gamma") makes a gamma smooth the same at any scan density;
for m = 60,000 it is the paper's plain sum.  Each fit is measured by
closest-point (foot-point) distances, in mm:

``eps_B_data``  mean distance of the fitting points (noisy, as scanned) to the
                surface -- the paper's eps_B, Fig. 3(a).  With noise sigma it cannot
                drop below about ``sigma * sqrt(2 / pi)``.
``eps_B_true``  mean distance of the noiseless true background points of the
                fitting region to the surface: how well the background itself is
                recovered where there is data.
``eps_I``       mean distance of the noiseless true background points inside the
                ignore area to the surface -- Fig. 3(b), what matters under a relief.

Foot points start from the parametrisation's (u, v).  A fit that the fitter
rejects as singular (gamma = 0 or tiny gamma over a hole with a fine net) is
recorded as NaN with its message; the study carries on.

Pure numpy (matplotlib's Agg canvas for the plot); no pymeshlab.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from .atomic import atomic_path
from .core.bspline import TENSIONS, BSplineFitter, design_matrix, foot_points
from .core.parametrisation import frame_all, parametrise
from .errors import FitError, MeshfiltersError, ParameterError
from .jsonio import json_text
from .synthetic import BACKGROUNDS, make_background_test

__all__ = ["gamma_control_study", "format_tables", "format_mm", "plot_study", "study_json",
           "output_stem", "write_outputs", "main", "DEFAULT_GAMMAS", "DEFAULT_NETS", "PAPER_GAMMA", "PAPER_NET"]

DEFAULT_GAMMAS = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)
#: Knot span shrinking by ~1.5 per step, as in the paper's Fig. 3.
DEFAULT_NETS = (6, 8, 12, 16, 24, 34)
#: The paper's recommended setting (Sec. 3.3).
PAPER_GAMMA = 1e-3
PAPER_NET = 16
#: Weiss's rule quoted in Sec. 3.3: the gamma whose data residual is 1.15 x the
#: residual without smoothing (here: at the smallest gamma that could be fitted).
WEISS_FACTOR = 1.15
#: Bicubic surfaces, as in the paper.
DEGREE = 3

_TABLES = (
    ("eps_B_data", "eps_B, data residual (paper's eps_B): mean distance of the fitting points to the surface"),
    ("eps_B_true", "eps_B, true surface: mean distance of the noiseless background of the fitting region to the surface"),
    ("eps_I", "eps_I: mean distance of the noiseless background inside the ignore area to the surface"),
)
#: Per-cell tables of float values (NaN where the fit failed).
_CELL_FLOAT_TABLES = ("eps_B_data", "eps_B_true", "eps_I", "eps_I_max", "fit_seconds", "measure_seconds")


# ------------------------------------------------------------------ the study
def _check_grid(gammas, nets):
    g = [float(x) for x in gammas]
    n = [int(x) for x in nets]
    if not g:
        raise ParameterError("gammas must list at least one tension weight")
    if not n:
        raise ParameterError("nets must list at least one control-net size")
    bad_g = [x for x in g if not (math.isfinite(x) and x >= 0.0)]
    if bad_g:
        raise ParameterError(f"every gamma must be a finite float >= 0, got {bad_g[0]!r}")
    bad_n = [x for x in n if x < 4]
    if bad_n:
        raise ParameterError(f"every net must be an int >= 4 (bicubic), got {bad_n[0]}")
    return g, n


def _zero_weakness(uv: np.ndarray, fitter: BSplineFitter) -> int:
    """Control points with no fitting point in their support (Weiss's sigma = 0).

    uv : (m, 2) float.  Same criterion as the fitter (diagonal of A^T A <= 0), but
    available even when every fit on this net fails.
    """
    A = design_matrix(uv, fitter.knots_u, fitter.knots_v, fitter.degree)
    support = np.asarray(A.multiply(A).sum(axis=0)).ravel()
    return int(np.count_nonzero(support <= 0))


def _nan_grid(rows, cols):
    return [[math.nan] * cols for _ in range(rows)]


def _best_gamma(gammas, row):
    v = np.asarray(row, dtype=np.float64)
    if not np.any(np.isfinite(v)):
        return None
    return gammas[int(np.nanargmin(v))]


def _weiss_gamma(gammas, row):
    """Largest gamma whose data residual is at most WEISS_FACTOR x the residual at
    the smallest gamma with a successful fit (None if nothing was fitted)."""
    order = np.argsort(gammas)
    v = np.asarray(row, dtype=np.float64)[order]
    g = np.asarray(gammas, dtype=np.float64)[order]
    ok = np.isfinite(v)
    if not ok.any():
        return None
    ref = v[ok][0]
    within = ok & (v <= WEISS_FACTOR * ref)
    return float(g[within].max())


@dataclass(frozen=True)
class _StudyData:
    """The test scan split into the fitting points and the ignore area, with their (u, v)."""

    n_vertices: int
    n_fit: int
    n_ignore: int
    uv_fit: np.ndarray  # (m, 2) parameters of the fitting points
    uv_ign: np.ndarray  # (k, 2) parameters of the ignore-area points
    P_fit: np.ndarray  # (m, 3) fitting points as scanned (noisy)
    T_fit: np.ndarray  # (m, 3) their noiseless true background points
    T_ign: np.ndarray  # (k, 3) noiseless true background inside the ignore area
    noiseless: bool  # the data are the truth: measure them once
    facts: dict  # JSON-able scan and parametrisation facts for the result


def _check_study(background, noise, n_vertices, gammas, nets, tension):
    """Validated ``(noise, gammas, nets)``; ParameterError on a bad argument."""
    if background not in BACKGROUNDS:
        raise ParameterError(f"background must be one of {BACKGROUNDS}, got {background!r}")
    if tension not in TENSIONS:
        raise ParameterError(f"tension must be one of {TENSIONS}, got {tension!r}")
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0.0):
        raise ParameterError(f"noise must be a finite float >= 0 (mm), got {noise!r}")
    if int(n_vertices) < 100:
        raise ParameterError(f"n_vertices must be an int >= 100, got {n_vertices!r}")
    gammas, nets = _check_grid(gammas, nets)
    return noise, gammas, nets


def _study_data(background, noise, n_vertices, seed) -> _StudyData:
    """Build the test scan, parametrise it once (fit mask: outside the ignore area) and split it."""
    scan = make_background_test(background, n_vertices=int(n_vertices), noise=noise, seed=int(seed))
    V = scan.vertices
    truth_pts = scan.truth["background_point"]
    ignore = np.asarray(scan.truth["ignore"], dtype=bool)
    hint = scan.truth["background_normal"].mean(axis=0)

    t0 = time.perf_counter()
    frame = frame_all(V, hint)
    par = parametrise(V, frame, fit_mask=~ignore)
    param_seconds = time.perf_counter() - t0
    fit = par.patch & ~ignore
    ign = par.patch & ignore
    if ign.sum() == 0:
        raise FitError("the ignore area of the test scan contains no vertex inside the parametrisation rectangle")
    uv_fit = par.uv[fit]
    clamped = np.any((uv_fit <= 0.0) | (uv_fit >= 1.0), axis=1)
    facts = {
        "n_fit_clamped": int(clamped.sum()),
        "patch_size_mm": [float(x) for x in frame.size],
        "parametrisation_rms": [float(x) for x in par.rms],
        "parametrisation_rounds": int(par.rounds),
        "parametrisation_seconds": param_seconds,
    }
    return _StudyData(n_vertices=int(V.shape[0]), n_fit=int(fit.sum()), n_ignore=int(ign.sum()),
                      uv_fit=uv_fit, uv_ign=par.uv[ign], P_fit=V[fit], T_fit=truth_pts[fit],
                      T_ign=truth_pts[ign], noiseless=noise == 0.0, facts=facts)


def _measure(surf, data: _StudyData) -> dict:
    """Foot-point distances of one fitted surface: the cell values of every table but the fit time."""
    t1 = time.perf_counter()
    fp_data = foot_points(surf, data.P_fit, data.uv_fit)
    fp_true = fp_data if data.noiseless else foot_points(surf, data.T_fit, data.uv_fit)
    fp_ign = foot_points(surf, data.T_ign, data.uv_ign)
    seconds = time.perf_counter() - t1
    unconverged = (np.count_nonzero(~fp_data.converged)
                   + (0 if data.noiseless else np.count_nonzero(~fp_true.converged))
                   + np.count_nonzero(~fp_ign.converged))
    return {
        "measure_seconds": seconds,
        "eps_B_data": float(fp_data.distance.mean()),
        "eps_B_true": float(fp_true.distance.mean()),
        "eps_I": float(fp_ign.distance.mean()),
        "eps_I_max": float(fp_ign.distance.max()),
        "foot_unconverged": int(unconverged),
    }


def _sweep(data: _StudyData, nets, gammas, tension, report) -> dict:
    """Fit and measure every (net, gamma) cell: the per-cell tables and the per-net zero weakness.

    A FitError leaves NaN (None for the counts) in the cell and its message in ``errors``.
    ``report(n)`` is called when net ``n`` is done.
    """
    rows, cols = len(nets), len(gammas)
    tables = {key: _nan_grid(rows, cols) for key in _CELL_FLOAT_TABLES}
    tables["foot_unconverged"] = [[None] * cols for _ in range(rows)]
    tables["errors"] = [[None] * cols for _ in range(rows)]
    zero_weakness = []
    for r, n in enumerate(nets):
        fitter = BSplineFitter(n, n, DEGREE, tension)
        zero_weakness.append(_zero_weakness(data.uv_fit, fitter))
        for c, gamma in enumerate(gammas):
            try:
                surf, rep = fitter.fit(data.uv_fit, data.P_fit, gamma)
            except FitError as e:
                tables["errors"][r][c] = str(e)
                continue
            tables["fit_seconds"][r][c] = rep.seconds
            for key, value in _measure(surf, data).items():
                tables[key][r][c] = value
        report(n)
    tables["zero_weakness"] = zero_weakness
    return tables


def gamma_control_study(background: str = "cylinder", noise: float = 0.0, n_vertices: int = 60_000,
                        gammas=DEFAULT_GAMMAS, nets=DEFAULT_NETS, seed: int = 0,
                        tension: str = "thin_plate", progress=None) -> dict:
    """The paper's Fig. 3 on a synthetic background with known truth.

    Every cell fits :class:`~meshfilters.core.bspline.BSplineFitter` to the points
    outside the ignore area, minimising
    ``(60000 / m) * sum |S(u_i, v_i) - p_i|^2 + gamma * tension`` over the m fitted
    points: the data term is scaled by 60000/m (README, "Units and scale of gamma"),
    so a gamma means the same smoothing at any ``n_vertices``; at m = 60,000 it is
    the paper's Eq. 2.

    Parameters
    ----------
    background : one of :data:`meshfilters.synthetic.BACKGROUNDS`
    noise : float >= 0, Gaussian scanner noise (mm), along the background normal
        (the synthetic scans' default depth noise)
    n_vertices : int, approximate vertex count (the paper's test: ~60k)
    gammas : sequence of float >= 0, tension weights (table columns)
    nets : sequence of int >= 4, ``n`` of the ``n x n`` control nets (table rows)
    seed : int, seed of the synthetic scan (sampling, noise, ignore polygon)
    tension : one of :data:`meshfilters.core.bspline.TENSIONS`
    progress : callable(str) or None, told when each net is done

    Returns
    -------
    dict of plain JSON-able values (floats, ints, str, None, lists).  Per-cell
    tables are lists of ``len(nets)`` rows of ``len(gammas)`` values (NaN where the
    fit failed): ``eps_B_data``, ``eps_B_true``, ``eps_I``, ``eps_I_max`` (mm),
    ``fit_seconds`` (the fit alone), ``measure_seconds`` (the foot points),
    ``foot_unconverged`` (count, None on failure) and ``errors`` (message or None).
    Per net: ``zero_weakness`` and ``best_gamma`` / ``weiss_gamma``.  Also the
    scan and parametrisation facts (``n_fit``, ``n_ignore``, ``n_fit_clamped`` =
    fitting points whose parameters lie on the boundary of [0, 1]^2, ...).
    """
    noise, gammas, nets = _check_study(background, noise, n_vertices, gammas, nets, tension)
    t_start = time.perf_counter()
    data = _study_data(background, noise, n_vertices, seed)

    def report(n):
        if progress is not None:
            progress(f"{background} noise {noise:g}: net {n}x{n} done "
                     f"({time.perf_counter() - t_start:.1f} s)")

    tables = _sweep(data, nets, gammas, tension, report)
    return _result(background, noise, seed, tension, n_vertices, gammas, nets, data, tables, t_start)


def _result(background, noise, seed, tension, n_vertices, gammas, nets, data: _StudyData, tables, t_start) -> dict:
    """The result dict of :func:`gamma_control_study` (keys in the order it has always had)."""
    out = {
        "background": background,
        "noise": noise,
        "seed": int(seed),
        "tension": tension,
        "degree": DEGREE,
        "units": "mm",
        "n_vertices_requested": int(n_vertices),
        "n_vertices": data.n_vertices,
        "n_fit": data.n_fit,
        "n_ignore": data.n_ignore,
        **data.facts,
        "gammas": gammas,
        "nets": nets,
    }
    for key in ("eps_B_data", "eps_B_true", "eps_I", "eps_I_max", "zero_weakness", "fit_seconds",
                "measure_seconds", "foot_unconverged", "errors"):
        out[key] = tables[key]
    out["best_gamma"] = {key: [_best_gamma(gammas, row) for row in tables[key]]
                         for key in ("eps_I", "eps_B_true", "eps_B_data")}
    out["weiss_gamma"] = [_weiss_gamma(gammas, row) for row in tables["eps_B_data"]]
    out["seconds"] = time.perf_counter() - t_start
    return out


# --------------------------------------------------------------------- output
def format_mm(value) -> str:
    """One table cell: three significant figures, 'fail' for NaN / None."""
    if value is None or not math.isfinite(float(value)):
        return "fail"
    return f"{float(value):#.3g}"


def _fmt_gamma(g) -> str:
    return "-" if g is None else ("0" if g == 0 else f"{g:.0e}")


def _table(title: str, nets, gammas, grid) -> list[str]:
    w = 9
    lines = [title + " [mm]", "  net \\ gamma " + "".join(f"{_fmt_gamma(g):>{w}}" for g in gammas)]
    for n, row in zip(nets, grid):
        lines.append(f"  {f'{n}x{n}':>11} " + "".join(f"{format_mm(v):>{w}}" for v in row))
    return lines


def format_tables(result: dict) -> str:
    """The eps_B (data residual and true surface) and eps_I tables in mm, nets as
    rows and gammas as columns, then per net the zero-weakness count, the best
    gamma for eps_I and eps_B (true) and Weiss's 1.15 gamma.  Accepts the dict of
    :func:`gamma_control_study` or its JSON (None for NaN)."""
    nets, gammas = result["nets"], result["gammas"]
    head = (f"Tension / control-net study (paper Fig. 3): {result['background']}, noise {result['noise']:g} mm, "
            f"{result['n_vertices']} vertices ({result['n_fit']} fitted, {result['n_ignore']} in the ignore area, "
            f"{result['n_fit_clamped']} fitted with clamped (u, v)), {result['tension']} tension")
    lines = [head, ""]
    for key, title in _TABLES:
        lines += _table(title, nets, gammas, result[key])
        lines.append("")
    lines.append("Per net: control points with zero weakness, best gamma (min eps_I, min eps_B true), "
                 f"Weiss gamma (data residual <= {WEISS_FACTOR} x at the smallest gamma)")
    lines.append(f"  {'net':>11} {'zero_w':>7} {'g(eps_I)':>9} {'eps_I':>9} {'g(eps_B)':>9} {'eps_B':>9} {'g_Weiss':>9}")
    for r, n in enumerate(nets):
        gi = result["best_gamma"]["eps_I"][r]
        gb = result["best_gamma"]["eps_B_true"][r]
        vi = min((v for v in result["eps_I"][r] if v is not None and math.isfinite(v)), default=None)
        vb = min((v for v in result["eps_B_true"][r] if v is not None and math.isfinite(v)), default=None)
        lines.append(f"  {f'{n}x{n}':>11} {result['zero_weakness'][r]:>7} {_fmt_gamma(gi):>9} {format_mm(vi):>9} "
                     f"{_fmt_gamma(gb):>9} {format_mm(vb):>9} {_fmt_gamma(result['weiss_gamma'][r]):>9}")
    failed = sum(e is not None for row in result["errors"] for e in row)
    if failed:
        first = next(e for row in result["errors"] for e in row if e is not None)
        lines.append(f"{failed} fit(s) failed (NaN), e.g.: {first}")
    return "\n".join(lines)


def _atomic_write(path: str, write) -> None:
    """Call ``write(tmp_path)`` on a temporary file next to ``path``, then rename it over ``path``."""
    with atomic_path(path) as tmp:
        write(tmp)


def plot_study(result: dict, path) -> str:
    """Fig. 3 as a PNG: (a) eps_B and (b) eps_I against log10 gamma, one curve per
    net (gamma = 0 columns and failed fits are left out).  Panel (a) draws the data
    residual solid and, when the data are noisy, the true-surface eps_B dashed.
    Written atomically (temporary file + os.replace).  Returns ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    g = np.asarray(result["gammas"], dtype=np.float64)
    keep = g > 0
    x = np.log10(g[keep])
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax_b, ax_i = fig.subplots(1, 2)
    colours = [f"C{i % 10}" for i in range(len(result["nets"]))]
    noisy = result["noise"] > 0
    for r, n in enumerate(result["nets"]):
        data = np.asarray(result["eps_B_data"][r], dtype=np.float64)[keep]
        true = np.asarray(result["eps_B_true"][r], dtype=np.float64)[keep]
        ign = np.asarray(result["eps_I"][r], dtype=np.float64)[keep]
        ax_b.plot(x, data, "o-", color=colours[r], ms=3.5, label=f"{n}x{n}")
        if noisy:
            ax_b.plot(x, true, "s--", color=colours[r], ms=2.5, lw=1.0)
        ax_i.plot(x, ign, "o-", color=colours[r], ms=3.5, label=f"{n}x{n}")
    for ax in (ax_b, ax_i):
        ax.set_xlabel("log10 gamma")
        ax.set_yscale("log")
        ax.axvline(math.log10(PAPER_GAMMA), color="0.6", lw=0.8, ls=":")
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
    ax_b.set_ylabel("eps_B (mm)")
    ax_i.set_ylabel("eps_I (mm)")
    sub = "solid: data residual (paper), dashed: vs noiseless truth" if noisy else "data residual (= vs truth, noiseless)"
    ax_b.set_title(f"(a) background region\n{sub}", fontsize=9)
    ax_i.set_title("(b) ignore area, vs noiseless truth", fontsize=9)
    ax_i.legend(title="control net", fontsize=8, title_fontsize=8)
    fig.suptitle(f"{result['background']}, noise {result['noise']:g} mm, {result['n_vertices']} vertices, "
                 f"{result['tension']} tension", fontsize=10)
    _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    return os.fspath(path)


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def study_json(result: dict) -> str:
    """Strict JSON of a study result (NaN written as null)."""
    return json_text(result)


def output_stem(background: str, noise: float) -> str:
    """``study_<background>_<noise>`` (noise as ``%g``: 0, 0.08, ...)."""
    return f"study_{background}_{float(noise):g}"


def write_outputs(result: dict, out_dir) -> dict:
    """Write ``out_dir/study_<background>_<noise>.json`` (strict JSON), ``.txt`` (the
    tables) and ``.png`` (the plot), each atomically; creates ``out_dir``.
    Returns {'json': path, 'txt': path, 'png': path}."""
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.join(os.fspath(out_dir), output_stem(result["background"], result["noise"]))
    paths = {"json": stem + ".json", "txt": stem + ".txt", "png": stem + ".png"}
    text = study_json(result)
    _atomic_write(paths["json"], lambda tmp: _write_text(tmp, text + "\n"))
    tables = format_tables(result)
    _atomic_write(paths["txt"], lambda tmp: _write_text(tmp, tables + "\n"))
    plot_study(result, paths["png"])
    return paths


# ------------------------------------------------------------------- command
class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise _UsageError(message)


def _float_list(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated floats, got {text!r}") from None


def _int_list(text):
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated ints, got {text!r}") from None


def _parser(prog):
    p = _Parser(prog=prog, description="Ground-truth study of the tension weight gamma and the control net "
                                       "(paper Sec. 3.3, Fig. 3) on a synthetic background with an ignore area.")
    p.add_argument("--background", choices=BACKGROUNDS, default="cylinder")
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian scanner noise in mm (default 0)")
    p.add_argument("--n-vertices", type=int, default=60_000, help="approximate vertex count (default 60000, the paper's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gammas", type=_float_list, default=list(DEFAULT_GAMMAS),
                   help="comma-separated tension weights (default 1e-5,3e-5,...,1e-1)")
    p.add_argument("--nets", type=_int_list, default=list(DEFAULT_NETS),
                   help="comma-separated control-net sizes n for n x n (default 6,8,12,16,24,34)")
    p.add_argument("--tension", choices=TENSIONS, default="thin_plate")
    p.add_argument("--out", default=os.path.join("out", "study"),
                   help="output folder for study_<background>_<noise>.png/.json/.txt (default out/study)")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    return p


def main(argv=None, prog: str | None = None) -> int:
    """``python -m meshfilters.study --background cylinder --noise 0.08 --out DIR``:
    prints the tables, writes ``DIR/study_<background>_<noise>.png``, ``.json`` and ``.txt``.
    Returns the exit status (0 ok, 1 failed, 2 bad arguments); errors are one line on stderr."""
    prog = prog or "python -m meshfilters.study"
    try:
        args = _parser(prog).parse_args(argv)
    except _UsageError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    try:
        say = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        result = gamma_control_study(args.background, args.noise, args.n_vertices, args.gammas, args.nets,
                                     args.seed, args.tension, progress=say)
        paths = write_outputs(result, args.out)
    except (MeshfiltersError, ValueError, OSError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1
    print(format_tables(result))
    print(f"wrote {paths['png']}, {paths['json']} and {paths['txt']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Files for reuse: the height map, the relief and the background as meshes,
the relief flattened, and a report (``meshfilters run ... --export DIR``).

The numbers come from :mod:`meshfilters.core.flatten` (pure functions); this
module only writes them, each file atomically (a temporary file renamed over
the destination), with plyfile, Pillow and json.  No pymeshlab here: the
array pipeline's result exports as well as a MeshSet's.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from .atomic import atomic_path
from .colors import colour_range, height_colors
from .core.background import BACKGROUND_RESOLUTION
from .core.bspline import BSplineSurface, grid_faces
from .core.flatten import SMOOTHING_SPACINGS, flatten, flattening, height_map
from .core.unroll import Unrolled
from .errors import InputError
from .jsonio import json_text, jsonable

#: Levels of the 16-bit PNG: 0 is "no data", 1..65535 span the heights.
PNG_LEVELS = 65535

#: report.png: the colour range is this percentile of |height| (a few
#: spikes do not wash the map out), the background's grey, the histograms'
#: bins and the resolution (a 1350 x 430 picture).
REPORT_RANGE_PERCENTILE = 99.5
BACKGROUND_SHADE = 0.35
HISTOGRAM_BINS = 120
REPORT_DPI = 90

FILES = ("heightmap.tif", "heightmap.png", "heightmap.json", "relief.ply", "relief_flat.ply", "background.ply",
         "background_net.ply", "report.json", "report.png", "project.mlp")

#: The layers of project.mlp besides the scan, in the order MeshLab lists them.
PROJECT_LAYERS = ("relief.ply", "background.ply")


@dataclass
class Extracted:
    """What an export needs of an extraction, per vertex (n,) of the scan:
    vertices (n, 3), faces (f, 3), label bool, height (signed along the
    background's outward normal: an engraved relief's are negative), patch
    bool (measured), foot_uv (n, 2) on ``surface`` (in the scan's
    coordinates, or the unrolled copy's when ``unrolled``: a background that
    wraps round an axis); ``sign`` +1 raised / -1 engraved; ``report``
    whatever the run reports (parameters, choices, timings), JSON-able."""

    vertices: np.ndarray
    faces: np.ndarray
    label: np.ndarray
    height: np.ndarray
    patch: np.ndarray
    foot_uv: np.ndarray
    surface: BSplineSurface
    sign: int = 1
    report: dict = field(default_factory=dict)
    unrolled: Unrolled | None = None

    def measured_vertices(self) -> np.ndarray:
        """The vertices in the coordinates ``surface`` lives in (unrolled, if the scan was)."""
        return self.vertices if self.unrolled is None else self.unrolled.to_working(self.vertices)

    def to_scan(self, points: np.ndarray) -> np.ndarray:
        """Points in ``surface``'s coordinates, in the scan's."""
        return points if self.unrolled is None else self.unrolled.from_working(points)

    @classmethod
    def from_result(cls, vertices: np.ndarray, faces: np.ndarray, result) -> "Extracted":
        """From :func:`meshfilters.core.extract_relief`'s result."""
        fit = result.fit
        report = {"sign": int(result.sign), "eps_B": float(fit.eps_B), "seconds": dict(result.seconds),
                  "control_net": list(result.surface.shape)}
        vertices = result.scan_points(vertices)  # the heights are of the scan with its spikes repaired
        return cls(np.asarray(vertices, float), np.asarray(faces), result.label, result.height, result.patch,
                   result.foot_uv, result.surface, int(result.sign), report, result.unrolled)


def write_ply(path: str, vertices: np.ndarray, faces: np.ndarray, quality: np.ndarray | None = None,
               rgb: np.ndarray | None = None, comment: str = "meshfilters export") -> None:
    """Binary PLY (x y z float, optional quality float and red green blue uchar, triangles)."""
    from plyfile import PlyData, PlyElement

    dt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if quality is not None:
        dt.append(("quality", "<f4"))
    if rgb is not None:
        dt += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    v = np.empty(len(vertices), dtype=dt)
    v["x"], v["y"], v["z"] = (vertices[:, k] for k in range(3))
    if quality is not None:
        v["quality"] = quality
    if rgb is not None:
        c = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
        v["red"], v["green"], v["blue"] = c[:, 0], c[:, 1], c[:, 2]
    f = np.empty(len(faces), dtype=[("vertex_indices", "<i4", (3,))])
    f["vertex_indices"] = faces
    ply = PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")], text=False,
                  byte_order="<", comments=[comment])
    with atomic_path(path) as tmp:
        ply.write(tmp)


def submesh(faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces whose three vertices are in ``keep`` (n,) bool, re-indexed onto
    the kept vertices they use.  Returns (vertex index (m,), faces (g, 3))."""
    F = np.asarray(faces)[np.all(np.asarray(keep, bool)[faces], axis=1)]
    used = np.unique(F)
    remap = np.full(len(keep), -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return used, remap[F]


def _png_levels(img: np.ndarray) -> tuple[np.ndarray, float, float]:
    """16-bit levels of a float image (NaN = 0) and (scale, offset): height =
    offset + scale * (level - 1)."""
    ok = np.isfinite(img)
    lo, hi = (float(img[ok].min()), float(img[ok].max())) if ok.any() else (0.0, 0.0)
    scale = (hi - lo) / (PNG_LEVELS - 1) or 1.0
    lev = np.zeros(img.shape, np.uint16)
    lev[ok] = 1 + np.rint((img[ok] - lo) / scale).astype(np.uint16)
    return lev, scale, lo


def _save_image(path: str, arr: np.ndarray, fmt: str) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format=fmt)


def write_report_png(path: str, hm, height: np.ndarray, label: np.ndarray, title: str = "") -> None:
    """A picture read at a glance: the height map, the labels with the
    boundary over it, and the height histograms of relief and background."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows, cols = hm.image.shape
    x0, y0 = hm.origin
    extent = (x0, x0 + cols * hm.pixel, y0, y0 + rows * hm.pixel)
    fig = Figure(figsize=(15, 4.8))  # no pyplot: the caller's backend and figures are left alone
    FigureCanvasAgg(fig)
    ax = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 0.9]})
    vr = colour_range(hm.image[np.isfinite(hm.image)], REPORT_RANGE_PERCENTILE)
    im = ax[0].imshow(hm.image, cmap="coolwarm", vmin=-vr, vmax=vr, extent=extent)
    fig.colorbar(im, ax=ax[0], shrink=0.8, label="height")
    ax[0].set_title("height map (lengths along the background)")
    shade = np.where(np.isfinite(hm.image), np.where(hm.label, 1.0, BACKGROUND_SHADE), np.nan)
    ax[1].imshow(shade, cmap="gray", vmin=0, vmax=1, extent=extent)
    ax[1].contour(hm.label.astype(float), levels=[0.5], colors="red", linewidths=0.8, extent=extent,
                  origin="upper")
    ax[1].set_title(f"relief (white) and its boundary: {int(label.sum())} of {label.size} vertices")
    for a in ax[:2]:
        a.set_xlabel("x")
        a.set_ylabel("y")
    lo, hi = np.percentile(height, [0.1, 99.9])
    bins = np.linspace(lo, hi, HISTOGRAM_BINS)
    ax[2].hist(height[~label], bins=bins, color="0.55", label="background", log=True)
    ax[2].hist(height[label], bins=bins, color="tab:red", alpha=0.7, label="relief", log=True)
    ax[2].set_xlabel("height")
    ax[2].set_ylabel("vertices")
    ax[2].legend()
    ax[2].set_title("heights of relief and background")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=REPORT_DPI)


def write_project(path: str, meshes: list[tuple[str, str]]) -> None:
    """A MeshLab project (.mlp) that opens ``meshes`` ((layer name, path)
    pairs) as layers, each with the identity transform; paths are written
    relative to the project."""
    from xml.sax.saxutils import quoteattr

    folder = os.path.dirname(os.path.abspath(path))
    identity = "\n".join(" ".join("1" if i == j else "0" for j in range(4)) + " " for i in range(4))
    layers = "".join(
        f' <MLMesh label={quoteattr(name)} visible="1" '
        f'filename={quoteattr(os.path.relpath(os.path.abspath(m), folder))}>\n'
        f'  <MLMatrix44>\n{identity}\n</MLMatrix44>\n </MLMesh>\n' for name, m in meshes)
    text = f"<!DOCTYPE MeshLabDocument>\n<MeshLabProject>\n <MeshGroup>\n{layers} </MeshGroup>\n <RasterGroup/>\n</MeshLabProject>\n"
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)


def export_folder(directory: str, what: str = "export") -> str:
    """``directory``, made if missing; InputError naming it (and ``what`` asked
    for it) if it is a file or cannot be made or written."""
    if os.path.exists(directory) and not os.path.isdir(directory):
        raise InputError(f"{what}: '{directory}' is a file, not a folder; give a folder to write the exports into")
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as e:
        raise InputError(f"{what}: cannot create the folder '{directory}' ({e.strerror}); give a writable folder") from None
    if not os.access(directory, os.W_OK):
        raise InputError(f"{what}: the folder '{directory}' is not writable; give a writable folder")
    return directory


def _measured(ex: Extracted) -> np.ndarray:
    """Indices of the vertices with a measurement: on the patch, with a finite
    height and foot point; InputError if fewer than 3."""
    ok = np.asarray(ex.patch, bool) & np.isfinite(ex.height) & np.all(np.isfinite(ex.foot_uv), axis=1)
    if ok.sum() < 3:
        raise InputError("export: no vertex is on the measured background patch with a finite height; "
                         "nothing to export (run the relief script first)")
    return np.flatnonzero(ok)


def _heightmap_meta(hm, ex: Extracted, smoothing: float) -> tuple[dict, np.ndarray]:
    """heightmap.json (how the images turn back into geometry) and the PNG's levels."""
    lev, scale, offset = _png_levels(hm.image)
    return {
        "pixel": hm.pixel, "rows": hm.image.shape[0], "cols": hm.image.shape[1],
        "origin": list(hm.origin),
        "axes": "x = column, y = up the image (row 0 on top); pixel (r, c) centre at "
                "(origin[0] + (c + 0.5) pixel, origin[1] + (rows - r - 0.5) pixel); lengths along the background",
        "height": "mesh units along the background's outward normal (the side the scan was taken from); "
                  f"the relief is {'raised (positive)' if ex.sign > 0 else 'engraved (negative)'}",
        "tif": {"file": "heightmap.tif", "dtype": "float32", "nodata": "NaN"},
        "png": {"file": "heightmap.png", "dtype": "uint16", "nodata": 0, "scale": scale, "offset": offset,
                "height": "offset + scale * (value - 1)"},
        "smoothing_spacings": smoothing,
        "background": _background_meta(ex),
    }, lev


def _background_meta(ex: Extracted) -> dict:
    """heightmap.json's description of the fitted background (and of the unrolled copy it lives on)."""
    meta = {"kind": "bicubic B-spline over [0, 1]^2", "control_net": list(ex.surface.shape),
            "degree": ex.surface.degree, "file": "background_net.ply (control points, row-major u then v)"}
    if ex.unrolled is not None:
        u = ex.unrolled
        meta.update(file="background_net.ply (control points mapped back round the axis one by one: the surface is "
                         "the B-spline on the unrolled copy x' = R (theta - theta0), y' = axial, z' = r - R)",
                    unrolled={"axis": u.axis, "centre": u.centre, "radius": u.radius, "e1": u.e1, "theta0": u.theta0})
    return meta


def _write_json(path: str, obj) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(json_text(obj, indent=2))


def export(ex: Extracted, directory: str, pixel: float = 0.0, smoothing: float = SMOOTHING_SPACINGS,
           scan_file: str | None = None) -> dict:
    """Write :data:`FILES` into ``directory`` (created if missing).  ``pixel``:
    the height map's pixel in mesh units (0: the vertex spacing);
    ``smoothing``: its local-linear radius in vertex spacings (0: linear
    interpolation); ``scan_file``: the saved scan, the first layer of
    project.mlp (the relief and the background follow).  Returns the height
    map's description (heightmap.json)."""
    pv = _measured(ex)
    folder = export_folder(directory)
    out = lambda name: os.path.join(folder, name)  # noqa: E731
    V, F, lab, h = ex.vertices, np.asarray(ex.faces), np.asarray(ex.label, bool), np.asarray(ex.height, float)
    flat = np.zeros_like(V)
    flat[pv] = flatten(ex.surface, ex.measured_vertices()[pv], ex.foot_uv[pv], h[pv], flattening(ex.surface))
    hm = height_map(flat[pv], lab[pv], pixel, smoothing)
    meta, lev = _heightmap_meta(hm, ex, smoothing)
    _save_image(out("heightmap.tif"), hm.image, "TIFF")
    _save_image(out("heightmap.png"), lev, "PNG")
    keep = np.zeros(len(V), bool)
    keep[pv] = lab[pv]
    idx, RF = submesh(F, keep)
    rgb = height_colors(h[idx], None, colour_range(h[pv]))
    write_ply(out("relief.ply"), V[idx], RF, h[idx], rgb, "meshfilters relief: quality = height")
    write_ply(out("relief_flat.ply"), flat[idx], RF, h[idx], rgb,
               "meshfilters relief flattened: x, y lengths along the background, z = height")
    Vs, Fs, _ = ex.surface.grid(BACKGROUND_RESOLUTION)
    write_ply(out("background.ply"), ex.to_scan(Vs), Fs, comment="meshfilters fitted background")
    nu, nv = ex.surface.shape
    write_ply(out("background_net.ply"), ex.to_scan(ex.surface.control.reshape(-1, 3)), grid_faces(nu, nv),
               comment=f"meshfilters background control net {nu} x {nv}, degree {ex.surface.degree}")
    _write_json(out("heightmap.json"), meta)
    _write_json(out("report.json"), dict(ex.report, vertices=len(V), relief_vertices=int(keep.sum()),
                                         measured_vertices=int(pv.size), relief_faces=len(RF), heightmap=meta))
    write_report_png(out("report.png"), hm, h[pv], lab[pv],
                     os.path.basename(scan_file) if scan_file else "meshfilters relief")
    layers = [(os.path.splitext(n)[0], out(n)) for n in PROJECT_LAYERS]
    write_project(out("project.mlp"), ([("scan", scan_file)] if scan_file else []) + layers)
    return jsonable(meta)


def read_flat_relief(path: str) -> tuple[np.ndarray, np.ndarray]:
    """A flattened relief to re-apply: ``relief_flat.ply`` (x, y, z = height,
    faces) or ``heightmap.json`` (its TIFF, a vertex per pixel with data).
    Returns (vertices (n, 3), faces (f, 3)); InputError naming the file if it
    is neither."""
    from plyfile import PlyData, PlyParseError

    if path.lower().endswith(".json"):
        from PIL import Image

        from .core.apply import height_map_mesh

        try:
            with open(path, encoding="utf-8") as fh:
                meta = json.load(fh)
            tif = os.path.join(os.path.dirname(os.path.abspath(path)), meta["tif"]["file"])
            with Image.open(tif) as im:
                img = np.array(im, dtype=np.float64)
            V, F = height_map_mesh(img, float(meta["pixel"]), tuple(meta["origin"]))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"'{path}' is not a meshfilters heightmap.json with its TIFF beside it ({e})") from None
        if F.size == 0:
            raise InputError(f"'{path}': the height map has no square of four pixels with data; nothing to apply")
        return V, F
    try:
        ply = PlyData.read(path, known_list_len={"face": {"vertex_indices": 3}})  # triangles: read as one array
        v = ply["vertex"]
        V = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)
        F = np.asarray(ply["face"]["vertex_indices"], dtype=np.int64).reshape(-1, 3)
    except (OSError, ValueError, KeyError, IndexError, PlyParseError) as e:
        raise InputError(f"'{path}' is not a flattened relief PLY (x, y, z = height and triangles): {e}") from None
    if F.size == 0 or F.max() >= len(V) or F.min() < 0 or not np.all(np.isfinite(V)):
        raise InputError(f"'{path}' has no valid triangles; give a relief_flat.ply written by --export")
    return V, F


def reapply(source: str, base, keep_border: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The relief in ``source`` (see :func:`read_flat_relief`) put onto
    ``base`` (a :class:`~meshfilters.core.apply.Base` or
    :class:`~meshfilters.core.apply.UVBase`), its border seated at height 0
    unless ``keep_border``.  Returns (vertices (n, 3), faces (f, 3), heights (n,))."""
    from .core.apply import UVBase, apply_onto_mesh, apply_relief, seat_border

    flat, faces = read_flat_relief(source)
    if not keep_border:
        flat = seat_border(flat, faces)
    V = apply_onto_mesh(flat, base) if isinstance(base, UVBase) else apply_relief(flat, base)
    return V, faces, flat[:, 2]

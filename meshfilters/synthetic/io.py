"""Reading and writing synthetic scans: binary PLY mesh plus ``.truth.npz``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_path


def _atomic_write(path, write):
    """Call ``write(fh)`` on a binary temporary file next to ``path``, then rename it over ``path``."""
    with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "wb") as fh:
        write(fh)


def _write_ply(path, vertices, faces, comment):
    """Binary little-endian PLY of ``vertices`` (x y z double) and triangles (uint8 count, int32 indices)."""
    from plyfile import PlyData, PlyElement

    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i4")
    vert = v.view([("x", "<f8"), ("y", "<f8"), ("z", "<f8")]).reshape(-1)
    face = f.view([("vertex_indices", "<i4", (3,))]).reshape(-1)
    ply = PlyData(
        [
            PlyElement.describe(vert, "vertex"),
            PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"}, val_types={"vertex_indices": "i4"}),
        ],
        text=False,
        byte_order="<",
        comments=[comment],
    )
    # plyfile serialises list properties row by row (~12 s for 4M faces), so
    # we let plyfile produce the header and write the payload in exactly the
    # layout plyfile uses for binary little-endian: vertex records, then per
    # face a uint8 count followed by three int32 indices.
    packed = np.empty(len(f), dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,))], align=False))
    packed["n"] = 3
    packed["v"] = f

    def write(fh):
        fh.write(ply.header.encode("ascii") + b"\n")
        fh.write(vert.tobytes())
        fh.write(packed.tobytes())

    _atomic_write(path, write)


def save_scan(scan, ply_path, truth_path=None):
    """Write a scan as binary PLY plus its truth as ``.npz``.

    Parameters
    ----------
    scan : SyntheticScan
    ply_path : str or path-like
        Output mesh (binary little-endian PLY; vertex ``x y z`` as double,
        faces as ``vertex_indices`` int lists).
    truth_path : str or path-like, optional
        Output truth file; default ``ply_path`` with its suffix replaced by
        ``.truth.npz``.  Holds every truth array plus ``meta`` as a JSON
        string.

    Returns
    -------
    tuple of str
        ``(ply_path, truth_path)``.  Both files are written atomically
        (temporary file in the same directory, then ``os.replace``).
    """
    ply_path = Path(ply_path)
    truth_path = ply_path.with_suffix(".truth.npz") if truth_path is None else Path(truth_path)
    comment = f"meshfilters.synthetic {scan.meta.get('background')}/{scan.meta.get('relief')}"
    _write_ply(ply_path, scan.vertices, scan.faces, comment)
    arrays = {k: np.asarray(val) for k, val in scan.truth.items()}
    arrays["meta"] = np.array(json.dumps(scan.meta, sort_keys=True))
    _atomic_write(truth_path, lambda fh: np.savez(fh, **arrays))
    return str(ply_path), str(truth_path)


def load_truth(path):
    """Read a truth file written by :func:`save_scan`.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict
        The truth arrays (see :class:`SyntheticScan`) and ``meta`` decoded
        back to a dict.
    """
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"][()])) if "meta" in z.files else {}
    out["meta"] = meta
    return out

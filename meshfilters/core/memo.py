"""The last result of an expensive pure function of arrays, kept by the
arrays' content.

A script's filters are separate calls on one MeshSet, and several of them
derive the same thing from the same mesh: the working copy of the scan
(unrolled, depth-scaled: 0.9 s a filter at 2M vertices) and the mesh
adjacency (1.2 s at 2M, in the SVM and the boundary stage).  Keyed by a
SHA-256 digest of the inputs' bytes (0.06 s for 96 MB), the second call
returns the first's result; any change to the mesh is a new key.  One entry
per function: a scan's run asks for the same thing again, never for an older
one.  The entries outlive the run (about 250 MB at 2M vertices): a host that
is done with a scan calls :func:`clear_all`, as ``meshfilters run`` and the
batch workers do after each file.
"""
from __future__ import annotations

import hashlib
import threading

import numpy as np


def content_key(*parts) -> bytes:
    """A digest of ``parts``: arrays (their dtype, shape and bytes) and plain
    values (their ``repr``)."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            # pymeshlab's matrices are column-major: their bytes as they lie, with the order in the key
            order = "F" if p.flags.f_contiguous and not p.flags.c_contiguous else "C"
            a = p.T if order == "F" else np.ascontiguousarray(p)
            h.update(f"{p.dtype.str}{p.shape}{order}".encode())
            h.update(a.data if a.size else b"")
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.digest()


def read_only(a: np.ndarray) -> np.ndarray:
    """``a``, no longer writeable: a kept result its callers share."""
    a.flags.writeable = False
    return a


_ALL: list = []  # every LastResult, for clear_all


def clear_all() -> None:
    """Drop every kept result (the memory of the last scan)."""
    for memo in _ALL:
        memo.clear()


class LastResult:
    """``memo(key, compute)``: ``compute()``'s result, or the last one when
    ``key`` is the last call's.  Callers must not modify what it returns
    (return copies of mutable results, or read-only arrays)."""

    def __init__(self):
        self._entry = (None, None)
        self._lock = threading.Lock()
        _ALL.append(self)

    def __call__(self, key: bytes, compute):
        with self._lock:
            last_key, value = self._entry
            if last_key != key:
                self._entry = (None, None)  # the old result is not held while the new one is computed
        if last_key == key:
            return value
        value = compute()
        with self._lock:
            self._entry = (key, value)
        return value

    def clear(self) -> None:
        with self._lock:
            self._entry = (None, None)

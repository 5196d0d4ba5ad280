"""meshfilters: MeshLab/pymeshlab filters that reverse-engineer reliefs from 3D scans.

The method runs on arrays with no pymeshlab at all (:mod:`meshfilters.core`)::

    from meshfilters.core import extract_relief
    result = extract_relief(vertices, faces)

With pymeshlab installed, ``import meshfilters`` also registers the filters
and binds each one as a ``pymeshlab.MeshSet`` method, the way pymeshlab binds
its own::

    import pymeshlab, meshfilters
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh("scan.ply")
    ms.compute_scalar_by_planarity_per_vertex(rings=2)
    meshfilters.run_script(ms, "relief")
"""
from __future__ import annotations

import importlib.util

from .errors import (FitError, InputError, MeshfiltersError, ParameterError, ScriptError,
                     UnknownFilterError)

__version__ = "0.1.0"


def _pymeshlab_installed() -> bool:
    try:
        return importlib.util.find_spec("pymeshlab") is not None
    except (ImportError, ValueError):  # blocked, or a broken installation
        return False


HAS_PYMESHLAB = _pymeshlab_installed()
_PYMESHLAB_ERROR = ""
if HAS_PYMESHLAB:
    try:
        from . import filters as _filters  # noqa: F401  (registers and binds every filter)
    except ImportError as _e:  # pymeshlab is there but does not load (e.g. a missing system library)
        HAS_PYMESHLAB, _PYMESHLAB_ERROR = False, f" (importing it failed: {_e})"


def _filter_layer():
    """The registry of filters, or a clear error where pymeshlab is missing."""
    if not HAS_PYMESHLAB:
        raise ImportError(f"meshfilters' filters need pymeshlab (pip install pymeshlab){_PYMESHLAB_ERROR}; "
                          "meshfilters.core runs the method on arrays without it")
    from . import registry
    return registry


def filter_list() -> list[str]:
    """Python names of our filters, sorted."""
    return sorted(_filter_layer().all_filters())


def apply_filter(ms, name: str, **params) -> dict:
    """Apply our filter ``name`` to ``ms`` (a pymeshlab.MeshSet) with ``params``; returns its result dict."""
    return _filter_layer().get(name)(ms, **params)


def print_filter_parameter_list(name: str) -> None:
    """Print a filter's description and its parameters with types, defaults and ranges."""
    print(_filter_layer().get(name).describe())


def __getattr__(name):  # run_script / run_chain load the script runner on first use
    if name in ("run_script", "run_chain"):
        _filter_layer()
        from . import script
        return getattr(script, name)
    raise AttributeError(f"module 'meshfilters' has no attribute {name!r}")


__all__ = [
    "filter_list", "apply_filter", "print_filter_parameter_list", "run_script", "run_chain",
    "MeshfiltersError", "ParameterError", "UnknownFilterError", "ScriptError", "InputError", "FitError",
]

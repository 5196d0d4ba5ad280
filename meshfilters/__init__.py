"""meshfilters: MeshLab/pymeshlab filters that reverse-engineer reliefs from 3D scans.

After ``import meshfilters`` every filter is also a ``pymeshlab.MeshSet`` method,
the way pymeshlab binds its own::

    import pymeshlab, meshfilters
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh("scan.ply")
    ms.compute_scalar_by_planarity_per_vertex(rings=2)
    meshfilters.run_script(ms, "relief")
"""
from __future__ import annotations

import pymeshlab

from . import filters as _filters  # noqa: F401  (registers every filter)
from .errors import (FitError, InputError, MeshfiltersError, ParameterError, ScriptError,
                     UnknownFilterError)
from .registry import all_filters, get

__version__ = "0.1.0"


def filter_list() -> list[str]:
    """Python names of our filters, sorted."""
    return sorted(all_filters())


def apply_filter(ms: pymeshlab.MeshSet, name: str, **params) -> dict:
    """Apply our filter ``name`` to ``ms`` with ``params``; returns its result dict."""
    return get(name)(ms, **params)


def print_filter_parameter_list(name: str) -> None:
    """Print a filter's description and its parameters with types, defaults and ranges."""
    print(get(name).describe())


def _bind(name: str):
    spec = get(name)

    def method(self, **params):
        return spec(self, **params)

    method.__name__ = name
    method.__doc__ = spec.describe()
    return method


for _name in all_filters():
    if hasattr(pymeshlab.MeshSet, _name) and not getattr(getattr(pymeshlab.MeshSet, _name), "_meshfilters", False):
        raise RuntimeError(f"filter {_name} would shadow a pymeshlab MeshSet method")
    _m = _bind(_name)
    _m._meshfilters = True
    setattr(pymeshlab.MeshSet, _name, _m)


from .script import run_chain, run_script  # noqa: E402
__all__ = [
    "filter_list", "apply_filter", "print_filter_parameter_list", "run_script", "run_chain",
    "MeshfiltersError", "ParameterError", "UnknownFilterError", "ScriptError", "InputError", "FitError",
]

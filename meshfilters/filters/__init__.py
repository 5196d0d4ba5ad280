"""Filter adapters: each reads the MeshSet, calls the pure core, writes results
back (see :mod:`meshfilters.meshset` for where).  Importing this package
registers every filter, in pipeline order, and binds each one as a
``pymeshlab.MeshSet`` method."""
import pymeshlab

from ..registry import all_filters, get
from . import cleaning, planarity, coarse, background, svm, output  # noqa: F401


def _method(name: str):
    spec = get(name)

    def method(self, **params):
        return spec(self, **params)

    method.__name__ = name
    method.__doc__ = spec.describe()
    method._meshfilters = True
    return method


def _bind_all() -> None:
    for name, spec in all_filters().items():
        if not spec.func.__module__.startswith(__name__):
            continue  # filters registered by other code bind themselves if they wish
        existing = getattr(pymeshlab.MeshSet, name, None)
        if existing is not None and not getattr(existing, "_meshfilters", False):
            raise RuntimeError(f"filter {name} would shadow a pymeshlab MeshSet method")
        setattr(pymeshlab.MeshSet, name, _method(name))


_bind_all()

"""Filter adapters: each reads the MeshSet, calls the pure core, writes results
back (see :mod:`meshfilters.meshset` for where).  Importing this package
registers every filter, in pipeline order."""
from . import planarity, coarse, background, svm, output  # noqa: F401

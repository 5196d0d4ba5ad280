"""Shared fixtures for the background-surface tests (bspline, parametrisation, filters)."""
import numpy as np
import pytest


@pytest.fixture
def rng():
    """A freshly seeded ``numpy.random.Generator`` (seed 12345), so every test
    that draws random inputs sees the same draws whatever the test order."""
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def meshset_from():
    """Factory ``meshset_from(vertices, faces, label='scan') -> pymeshlab.MeshSet``.

    Builds a MeshSet whose only (and current) layer is the triangle mesh given
    by ``vertices`` (n, 3) float and ``faces`` (f, 3) int.  Custom attributes
    must be added afterwards, on the MeshSet (adding them to a standalone
    ``pymeshlab.Mesh`` before ``add_mesh`` crashes later filters).  Importing
    ``meshfilters`` binds our filters as MeshSet methods.
    """
    import pymeshlab

    import meshfilters  # noqa: F401  (binds the filters as MeshSet methods)

    def build(vertices, faces, label="scan"):
        ms = pymeshlab.MeshSet()
        mesh = pymeshlab.Mesh(vertex_matrix=np.asarray(vertices, dtype=np.float64),
                              face_matrix=np.asarray(faces, dtype=np.int32))
        ms.add_mesh(mesh, label)
        return ms

    return build

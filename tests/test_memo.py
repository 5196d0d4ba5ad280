"""The last result of a pure function of arrays (meshfilters.core.memo), and
the two results a script's filters share through it."""
import numpy as np
import pytest

from meshfilters.core.memo import LastResult, content_key
from meshfilters.core.topology import vertex_adjacency


def test_content_key_tells_content_dtype_shape_and_values_apart():
    a = np.arange(12.0).reshape(4, 3)
    assert content_key(a) == content_key(a.copy())
    assert content_key(a[:, 0]) == content_key(a[:, 0].copy())  # a strided view: its values
    assert content_key(a) != content_key(a.astype(np.float32))
    assert content_key(a) != content_key(a.reshape(3, 4))
    b = a.copy()
    b[2, 1] += 1e-12
    assert content_key(a) != content_key(b)
    assert content_key(a, 1) != content_key(a, 2) and content_key(a, None) != content_key(a)


def test_last_result_computes_once_per_key_and_again_for_a_new_one():
    calls = []
    memo = LastResult()

    def compute(v):
        calls.append(v)
        return v * 2

    assert memo(b"k1", lambda: compute(1)) == 2
    assert memo(b"k1", lambda: compute(1)) == 2
    assert memo(b"k2", lambda: compute(5)) == 10
    assert memo(b"k1", lambda: compute(1)) == 2  # one entry: the old key is computed again
    assert calls == [1, 5, 1]


def test_vertex_adjacency_is_shared_but_each_caller_gets_its_own_copy():
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    a = vertex_adjacency(faces, 4)
    a.data[:] = False  # a caller spoiling its copy
    b = vertex_adjacency(faces, 4)
    assert b.nnz == 10 and b.data.all()
    assert vertex_adjacency(faces, 5).shape == (5, 5)  # another vertex count is another key


def test_a_scripts_filters_share_one_working_copy_until_the_mesh_changes():
    pymeshlab = pytest.importorskip("pymeshlab")
    from meshfilters import meshset as mds

    rng = np.random.default_rng(0)
    V = rng.uniform(0, 10, (400, 3))
    V[:, 2] *= 0.01
    faces = np.array([[i, i + 1, i + 2] for i in range(398)])
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, faces))
    V1, N1, _ = mds.working_scan(ms)
    V2, _, _ = mds.working_scan(ms)
    assert V2 is V1 and not V1.flags.writeable  # shared, and no filter can spoil it
    with pytest.raises(ValueError):
        V1[0, 0] = 1.0
    mds.set_coarse_region(ms, V[:, 0] < 5, 1)  # the coarse region is part of the key
    V3, _, _ = mds.working_scan(ms)
    assert V3 is not V1 and np.array_equal(V3, V1)


def test_clear_all_drops_what_every_memo_keeps():
    from meshfilters.core import memo

    calls = []
    m = LastResult()
    m(b"k", lambda: calls.append(1))
    memo.clear_all()
    m(b"k", lambda: calls.append(2))
    assert calls == [1, 2]

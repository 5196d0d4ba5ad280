"""Parameter tests GENERATED from the filter registry.

Every filter in ``meshfilters.filter_list()`` and every ``Param`` it declares is
parametrised here, so a newly registered filter is covered without editing this file.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pymeshlab
import pytest

import meshfilters
from meshfilters import registry
from meshfilters.errors import ParameterError, UnknownFilterError

# the filters this package ships (other test modules register testonly_ filters)
FILTERS = [f for f in meshfilters.filter_list() if registry.get(f).func.__module__.startswith("meshfilters.")]
PARAMS = [(f, p) for f in FILTERS for p in registry.get(f).params]
INVALID = [(f, p, bad) for f, p in PARAMS for bad in p.invalid_examples()]
README = Path(__file__).resolve().parent.parent / "README.md"


def _pid(x):
    return x.name if hasattr(x, "kind") else repr(x)


def _sphere():
    ms = pymeshlab.MeshSet()
    ms.create_sphere()
    return ms


def _state(ms):
    m = ms.current_mesh()
    return (ms.mesh_number(), m.vertex_number(), m.face_number(),
            m.vertex_selection_array().copy(), m.vertex_matrix().copy(), m.has_vertex_scalar(),
            m.has_vertex_color())


def _assert_untouched(ms, before):
    after = _state(ms)
    assert after[:3] == before[:3]
    np.testing.assert_array_equal(after[3], before[3])
    np.testing.assert_array_equal(after[4], before[4])
    assert after[5:] == before[5:]


def _same(p, a, b):
    if p.kind == "points":
        return np.array_equal(np.asarray(a, dtype=float).reshape(-1, 3), np.asarray(b, dtype=float).reshape(-1, 3))
    return type(a) is type(b) and a == b


def _other_valid(p):
    """A valid value different from the default."""
    d = p.validate("x", p.default)
    if p.kind == "bool":
        return not d
    if p.kind == "enum":
        return next(c for c in p.choices if c != d)
    if p.kind == "string":
        return d + "_other"
    if p.kind == "path":
        return "some dir/picked points.pp"
    if p.kind == "points":
        return np.array([[1.0, 2.0, 3.0], [-4.5, 0.125, 6e-3], [7.0, 8.0, 9.0]])
    step = 1 if p.kind == "int" else 0.5
    for cand in (d + step, d - step, d + 2 * step):
        try:
            v = p.validate("x", cand)
        except ParameterError:
            continue
        if v != d:
            return v
    pytest.fail(f"no other valid value found for {p.name}: extend _other_valid for this kind of range")


def _message_prefix(filter_name, p):
    return f"The '{p.name}' parameter of {filter_name} must be {p.allowed()}. Got "


# ------------------------------------------------------------------ invalid values
@pytest.mark.parametrize("filter_name,p,bad", INVALID, ids=[f"{f}-{p.name}-{bad!r}" for f, p, bad in INVALID])
def test_invalid_value_refused_before_touching_mesh(filter_name, p, bad):
    ms = _sphere()
    before = _state(ms)
    with pytest.raises(ParameterError) as ei:
        meshfilters.apply_filter(ms, filter_name, **{p.name: bad})
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(_message_prefix(filter_name, p)), msg
    assert msg.endswith(" instead."), msg
    assert msg == _message_prefix(filter_name, p) + f"{bad!r} instead."
    _assert_untouched(ms, before)


@pytest.mark.parametrize("filter_name,p,bad", INVALID, ids=[f"{f}-{p.name}-{bad!r}" for f, p, bad in INVALID])
def test_invalid_value_refused_by_meshset_method(filter_name, p, bad):
    ms = _sphere()
    before = _state(ms)
    with pytest.raises(ParameterError) as ei:
        getattr(ms, filter_name)(**{p.name: bad})
    assert str(ei.value) == _message_prefix(filter_name, p) + f"{bad!r} instead."
    _assert_untouched(ms, before)


# ------------------------------------------------------------------ defaults and round trips
@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_default_validates_to_itself(filter_name, p):
    v = p.validate(filter_name, p.default)
    if p.kind == "points":
        assert isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[1] == 3
        assert _same(p, p.validate(filter_name, v), v)
    else:
        assert _same(p, v, p.default), (v, p.default)
    if p.kind == "enum":
        assert p.default in p.choices


@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_text_round_trip(filter_name, p):
    for value in (p.validate(filter_name, p.default), _other_valid(p)):
        text = p.to_text(value)
        assert isinstance(text, str)
        back = p.parse_text(filter_name, text)
        assert _same(p, back, value), (value, text, back)


@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_raw_default_text_round_trip(filter_name, p):
    """parse_text(to_text(default)) with the default exactly as declared."""
    text = p.to_text(p.default)
    assert _same(p, p.parse_text(filter_name, text), p.validate(filter_name, p.default))


@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_mlx_attrs_round_trip(filter_name, p):
    for value in (p.validate(filter_name, p.default), _other_valid(p)):
        attrs = p.to_mlx_attrs(value)
        assert attrs["name"] == p.name
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in attrs.items())
        back = p.from_mlx_attrs(filter_name, attrs)
        assert _same(p, back, value), (value, attrs, back)


@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_other_valid_value_accepted_by_resolve(filter_name, p):
    spec = registry.get(filter_name)
    v = _other_valid(p)
    resolved = spec.resolve({p.name: v})
    assert _same(p, resolved[p.name], v)
    assert set(resolved) == {q.name for q in spec.params}


# ------------------------------------------------------------------ unknown names
@pytest.mark.parametrize("filter_name,p", PARAMS, ids=[f"{f}-{p.name}" for f, p in PARAMS])
def test_misspelt_parameter_suggests_real_name(filter_name, p):
    typo = p.name + p.name[-1]
    ms = _sphere()
    before = _state(ms)
    with pytest.raises(ParameterError) as ei:
        meshfilters.apply_filter(ms, filter_name, **{typo: p.default})
    msg = str(ei.value)
    assert "\n" not in msg
    assert filter_name in msg and f"'{typo}'" in msg
    assert "Did you mean" in msg and repr(p.name) in msg.split("Did you mean", 1)[1], msg
    _assert_untouched(ms, before)


@pytest.mark.parametrize("filter_name", FILTERS)
def test_unknown_parameter_names_filter(filter_name):
    ms = _sphere()
    with pytest.raises(ParameterError) as ei:
        meshfilters.apply_filter(ms, filter_name, zzz_not_a_parameter=1)
    assert filter_name in str(ei.value) and "zzz_not_a_parameter" in str(ei.value)


@pytest.mark.parametrize("filter_name", FILTERS)
def test_unknown_filter_suggests_close_match(filter_name):
    typo = filter_name[:-2] + filter_name[-1] + filter_name[-2]  # swap the last two letters
    ms = _sphere()
    with pytest.raises(UnknownFilterError) as ei:
        meshfilters.apply_filter(ms, typo)
    msg = str(ei.value)
    assert typo in msg and "Did you mean" in msg and repr(filter_name) in msg, msg
    with pytest.raises(UnknownFilterError):
        registry.get(typo)


def test_unknown_filter_without_close_match():
    with pytest.raises(UnknownFilterError) as ei:
        meshfilters.apply_filter(_sphere(), "qqqq")
    assert "'qqqq'" in str(ei.value)


# ------------------------------------------------------------------ declarations
@pytest.mark.parametrize("filter_name", FILTERS)
def test_bound_as_meshset_method(filter_name):
    method = getattr(pymeshlab.MeshSet, filter_name)
    assert getattr(method, "_meshfilters", False)
    assert method.__name__ == filter_name
    assert method.__doc__ == registry.get(filter_name).describe()
    assert callable(getattr(_sphere(), filter_name))


@pytest.mark.parametrize("filter_name", FILTERS)
def test_meshset_method_same_unknown_param_error(filter_name):
    ms = _sphere()
    with pytest.raises(ParameterError) as a:
        meshfilters.apply_filter(ms, filter_name, zzz=1)
    with pytest.raises(ParameterError) as b:
        getattr(ms, filter_name)(zzz=1)
    assert str(a.value) == str(b.value)


@pytest.mark.parametrize("filter_name", FILTERS)
def test_declaration(filter_name):
    spec = registry.get(filter_name)
    assert spec.name == filter_name
    assert re.fullmatch(r"[a-z][a-z0-9_]*", filter_name)
    assert filter_name.startswith(("compute_", "generate_", "meshing_"))
    assert "_by_" in filter_name or filter_name.startswith("generate_")
    assert spec.display_name.startswith("Relief:")
    assert registry.get(spec.display_name) is spec
    assert spec.description.strip()
    assert isinstance(spec.returns, tuple) and spec.returns
    assert all(isinstance(k, str) and k for k in spec.returns)
    names = [p.name for p in spec.params]
    assert len(names) == len(set(names))
    for p in spec.params:
        assert p.description.strip()
    assert filter_name not in dir(pymeshlab.MeshSet) or getattr(getattr(pymeshlab.MeshSet, filter_name), "_meshfilters")


def test_filter_list_sorted_and_complete():
    assert FILTERS == sorted(f for f, s in registry.all_filters().items() if s.func.__module__.startswith("meshfilters."))
    assert meshfilters.filter_list() == sorted(registry.all_filters())
    assert len(FILTERS) >= 1
    display = [registry.get(f).display_name for f in FILTERS]
    assert len(set(display)) == len(display)


def test_readme_reference_up_to_date():
    text = README.read_text(encoding="utf-8")
    assert registry.readme_with_reference(text) == text, "README filter reference is stale: regenerate it"

"""Parameter tests GENERATED from the filter registry.

Every filter in ``meshfilters.filter_list()`` and every ``Param`` it declares is
parametrised here, so a newly registered filter is covered without editing this file.
Also: the declarations made for MeshLab's own Params (``params.mlx_param``) and the
"Did you mean" hint every unknown name gets.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pymeshlab
import pytest

import meshfilters
from meshfilters import builtins, params, registry
from meshfilters.errors import ParameterError, UnknownFilterError, did_you_mean

# the filters this package ships (other test modules register testonly_ filters)
FILTERS = [f for f in meshfilters.filter_list() if registry.get(f).func.__module__.startswith("meshfilters.")]
PARAMS = [(f, p) for f in FILTERS for p in registry.get(f).params]
INVALID = [(f, p, bad) for f, p in PARAMS for bad in p.invalid_examples()]
README = Path(__file__).resolve().parent.parent / "README.md"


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
# the two ways of calling one of our filters: meshfilters.apply_filter and the MeshSet method
CALLS = (lambda ms, name, **kw: meshfilters.apply_filter(ms, name, **kw),
         lambda ms, name, **kw: getattr(ms, name)(**kw))


@pytest.mark.parametrize("filter_name,p,bad", INVALID, ids=[f"{f}-{p.name}-{bad!r}" for f, p, bad in INVALID])
def test_invalid_value_refused_before_touching_mesh(filter_name, p, bad):
    """Both ways of calling a filter refuse the value with the same one-line message."""
    for call in CALLS:
        ms = _sphere()
        before = _state(ms)
        with pytest.raises(ParameterError) as ei:
            call(ms, filter_name, **{p.name: bad})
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
    messages = set()
    for call in CALLS:
        with pytest.raises(ParameterError) as ei:
            call(_sphere(), filter_name, zzz_not_a_parameter=1)
        messages.add(str(ei.value))
    (msg,) = messages  # the same from both
    assert filter_name in msg and "zzz_not_a_parameter" in msg and "Its parameters are:" in msg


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
def test_declaration(filter_name):
    spec = registry.get(filter_name)
    assert spec.name == filter_name
    assert re.fullmatch(r"[a-z][a-z0-9_]*", filter_name)
    assert filter_name.startswith(("compute_", "generate_", "meshing_"))
    # pymeshlab's own: compute_..._by_..._per_..., generate_..., meshing_repair_non_manifold_edges
    assert "_by_" in filter_name or filter_name.startswith(("generate_", "meshing_"))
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


def test_readme_reference_up_to_date():
    text = README.read_text(encoding="utf-8")
    assert registry.readme_with_reference(text) == text, "README filter reference is stale: regenerate it"


# ------------------------------------------------------------------ MeshLab's Params
# Rich types with no Param kind: a built-in's Param of these types is passed on unchecked
UNCHECKED_RICH_TYPES = {"RichColor", "RichPosition", "RichDirection", "RichMatrix44f", "RichShotf"}


def test_every_rich_type_of_the_catalogue_is_handled():
    data = json.loads(builtins.CATALOGUE_PATH.read_text(encoding="utf-8"))
    seen = {p[2] for rec in data["filters"].values() for p in rec["params"] or () if p[2]}
    assert seen <= set(params.RICH_TYPES) | UNCHECKED_RICH_TYPES, seen - set(params.RICH_TYPES)
    assert {"RichBool", "RichInt", "RichFloat", "RichEnum", "RichAbsPerc"} <= seen


@pytest.mark.parametrize("rich", sorted(params.RICH_TYPES))
def test_mlx_param_declares_each_rich_type(rich):
    attrs = {"name": "someParam", "type": rich, "value": "0", "min": "0", "max": "10",
             "enum_cardinality": "2", "enum_val0": "Alpha", "enum_val1": "Beta"}
    p = params.mlx_param(attrs)
    assert p.name == "someParam" and p.kind == params.RICH_TYPES[rich][0]
    assert p.allowed()
    valid = {"bool": "true", "int": "3", "float": "2.5", "enum": "1", "string": "x > 0", "path": "a.ply"}[p.kind]
    text = p.to_mlx_value(p.check("f", valid))
    assert p.to_mlx_value(p.check("f", text)) == text  # MeshLab text reads back to itself
    with pytest.raises(ParameterError, match=r"^The 'someParam' parameter of f must be "):
        p.check("f", None)


def test_mlx_param_ranges_and_unknown_types():
    slider = params.mlx_param({"name": "perc", "type": "RichDynamicFloat", "min": "0", "max": "100"})
    assert slider.check("f", "100") == 100.0
    with pytest.raises(ParameterError, match=r"in the range \[0\.0, 100\.0\]\. Got 100\.5 instead"):
        slider.check("f", "100.5")
    assert params.mlx_param({"name": "f", "type": "RichFloat"}).allowed() == "a finite float"
    with pytest.raises(ParameterError):
        params.mlx_param({"name": "f", "type": "RichFloat"}).check("f", float("inf"))
    with pytest.raises(ParameterError):
        params.mlx_param({"name": "m", "type": "RichMesh"}).check("f", -1)
    enum = params.mlx_param({"name": "e", "type": "RichEnum", "enum_cardinality": "2",
                             "enum_val0": "RGB", "enum_val1": "Viridis"})
    assert enum.to_mlx_value(enum.check("f", "Viridis")) == "1" and enum.check("f", "0") == "RGB"
    for attrs in ({"name": "c", "type": "RichColor"}, {"name": "u"},
                  {"name": "e", "type": "RichEnum", "enum_cardinality": "0"}):
        assert params.mlx_param(attrs) is None


# ------------------------------------------------------------------ the hint
def test_did_you_mean():
    assert did_you_mean("gama", ["gamma", "n_u", "n_v"]) == " Did you mean 'gamma'?"
    assert did_you_mean("qqqq", ["gamma"]) == ""
    assert did_you_mean("x", []) == ""
    assert did_you_mean("abcd", ["abce", "abcf", "abcg", "abch"], n=2).count("'") == 4
    # a looser cutoff finds more; the name itself is never suggested
    assert did_you_mean("cond", ["condselect"]) == "" and did_you_mean("cond", ["condselect"], cutoff=0.5)
    assert did_you_mean("gamma", ["gamma", "gammas"]) == " Did you mean 'gammas'?"
    # forms compared, names shown: two forms of one name show it once
    show = {"remove_dups": "Remove Dups", "meshing_remove_dups": "Remove Dups"}
    assert did_you_mean("remove_dup", show, show=show) == " Did you mean 'Remove Dups'?"


"""Tests of meshfilters.script: running .mlx scripts and Python chains."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest

import meshfilters
from meshfilters import builtins, mlx, registry, script
from meshfilters.errors import (FitError, InputError, ParameterError, ScriptError,
                                UnknownFilterError)
from meshfilters.params import Param

# ---------------------------------------------------------------- test-only filters
# Registered at import (guarded against a second import); testonly_ marks them.
if not registry.has("testonly_script_set_attribute"):
    @registry.register(
        name="testonly_script_set_attribute",
        display_name="Test Only: Set Constant Attribute",
        description="Writes a constant per-vertex custom scalar attribute (tests only).",
        params=(
            Param("attr_name", "string", "testonly_attr", "Attribute name."),
            Param("value", "float", 1.0, "The constant.", low=-1e6, high=1e6),
            Param("where", "enum", "all", "Which vertices get it (the others get 0).",
                  choices=("all", "selected")),
        ),
        returns=("vertices",),
    )
    def _testonly_set_attribute(ms, attr_name, value, where):
        m = ms.current_mesh()
        if where == "all":
            arr = np.full(m.vertex_number(), value, dtype=np.float64)
        else:
            arr = np.where(m.vertex_selection_array(), value, 0.0)
        m.add_vertex_custom_scalar_attribute(arr, attr_name)
        return {"vertices": m.vertex_number()}

if not registry.has("testonly_script_count_selection"):
    @registry.register(
        name="testonly_script_count_selection",
        display_name="Test Only: Count Selection",
        description="Returns the vertex count and the number of selected vertices (tests only).",
        params=(Param("min_count", "int", 0, "Fail when fewer vertices are selected.", low=0, high=10**9),),
        returns=("vertex_count", "selected_vertices"),
    )
    def _testonly_count_selection(ms, min_count):
        m = ms.current_mesh()
        selected = int(np.count_nonzero(m.vertex_selection_array()))
        if selected < min_count:
            raise FitError(f"only {selected} vertices are selected, fewer than min_count={min_count}")
        return {"vertex_count": m.vertex_number(), "selected_vertices": selected}


def sphere() -> pymeshlab.MeshSet:
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)
    return ms


def write(tmp_path, name, body) -> str:
    fn = tmp_path / name
    fn.write_text("<!DOCTYPE FilterScript>\n<FilterScript>\n" + body + "</FilterScript>\n")
    return str(fn)


COUNT = '<filter name="Test Only: Count Selection"/>\n'
DEDUP = '<filter name="Remove Duplicate Vertices"/>\n'
SMOOTH = ('<filter name="Laplacian Smooth"><Param name="stepSmoothNum" value="3" type="RichInt"/>'
          '<Param name="Boundary" value="true" type="RichBool"/><Param name="cotangentWeight" value="true" '
          'type="RichBool"/><Param name="Selected" value="false" type="RichBool"/></filter>\n')


def select(cond: str) -> str:
    cond = cond.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return (f'<filter name="Conditional Vertex Selection"><Param name="condSelect" value="{cond}" '
            f'type="RichString"/></filter>\n')


# ---------------------------------------------------------------- round trip
def test_round_trip_and_run(tmp_path):
    steps = [
        mlx.builtin_step("meshing_remove_duplicate_vertices"),
        mlx.builtin_step("compute_selection_by_condition_per_vertex", condselect="(x > 0.3) && (y > -0.5)"),
        ("testonly_script_count_selection", {"min_count": 1}),
        mlx.builtin_step("meshing_remove_connected_component_by_diameter",
                         mincomponentdiag=pymeshlab.PercentageValue(5)),
        ("Test Only: Set Constant Attribute", {"attr_name": "rt_attr", "value": 2.5, "where": "selected"}),
    ]
    fn = tmp_path / "relief.mlx"
    mlx.write_script(steps, fn)
    back = mlx.read_script(fn)
    assert [s.display_name for s in back.steps] == [
        "Remove Duplicate Vertices", "Conditional Vertex Selection", "Test Only: Count Selection",
        "Remove Isolated pieces (wrt Diameter)", "Test Only: Set Constant Attribute"]
    assert back.steps[1].param_attrs("condSelect")["value"] == "(x > 0.3) && (y > -0.5)"
    spec = registry.get("testonly_script_set_attribute")
    got = {a["name"]: spec.param(a["name"]).from_mlx_attrs(spec.name, a) for a in back.steps[4].params}
    assert got == {"attr_name": "rt_attr", "value": 2.5, "where": "selected"}

    ms = sphere()
    v = ms.current_mesh().vertex_matrix()
    expected = int(np.count_nonzero((v[:, 0] > 0.3) & (v[:, 1] > -0.5)))
    seen = []
    results = meshfilters.run_script(ms, fn, progress=lambda name, secs: seen.append((name, secs)))
    assert len(results) == 5
    assert results[0] == results[1] == results[3] == {}
    assert results[2] == {"vertex_count": 642, "selected_vertices": expected}
    assert results[4] == {"vertices": 642}
    m = ms.current_mesh()
    assert int(m.vertex_selection_array().sum()) == expected  # the built-in's selection
    attr = m.vertex_custom_scalar_attribute_array("rt_attr")  # our attribute
    np.testing.assert_array_equal(attr, np.where(m.vertex_selection_array(), 2.5, 0.0))
    assert [n for n, _ in seen] == [s.display_name for s in back.steps]
    assert all(secs >= 0 for _, secs in seen)


def test_history_is_left_as_found(tmp_path):
    ms = sphere()
    ms.compute_normal_per_vertex()
    before = tmp_path / "before.mlx"
    ms.save_filter_script(str(before))
    fn = write(tmp_path, "s.mlx", DEDUP + select("x > 0") + COUNT)
    meshfilters.run_script(ms, fn)
    after = tmp_path / "after.mlx"
    ms.save_filter_script(str(after))
    assert after.read_text() == before.read_text()
    # nothing of the run stays loaded: re-applying the history changes no selection
    ms.set_selection_none()
    ms.clear_filter_script()
    meshfilters.run_script(ms, fn)
    ms.set_selection_none()
    ms.apply_filter_script()
    assert ms.current_mesh().selected_vertex_number() == 0


# ---------------------------------------------------------------- checked before running
def test_unknown_filter_fails_before_anything_runs(tmp_path):
    fn = write(tmp_path, "relief.mlx", SMOOTH + select("x > 0") + '<filter name="Foo Bar"/>\n' + COUNT)
    ms = sphere()
    v0 = ms.current_mesh().vertex_matrix().copy()
    with pytest.raises(ScriptError, match=r"^script '.*relief\.mlx', filter 3: unknown filter 'Foo Bar'"):
        meshfilters.run_script(ms, fn)
    m = ms.current_mesh()
    np.testing.assert_array_equal(m.vertex_matrix(), v0)  # the smoothing did not run
    assert m.selected_vertex_number() == 0


def test_unknown_filter_suggests_close_names(tmp_path):
    fn = write(tmp_path, "s.mlx", DEDUP + '<filter name="Remove Duplicate Vertice"/>\n')
    with pytest.raises(ScriptError, match=r"filter 2: unknown filter 'Remove Duplicate Vertice'\. "
                                          r"Did you mean 'Remove Duplicate Vertices'"):
        meshfilters.run_script(sphere(), fn)
    fn = write(tmp_path, "t.mlx", '<filter name="Test Only: Count Selektion"/>\n')
    with pytest.raises(ScriptError, match="Did you mean 'Test Only: Count Selection'"):
        meshfilters.run_script(sphere(), fn)
    # the rule ignores case, pymeshlab does not: a wrongly cased built-in is unknown
    fn = write(tmp_path, "u.mlx", '<filter name="remove duplicate vertices"/>\n')
    with pytest.raises(ScriptError, match="Did you mean 'Remove Duplicate Vertices'"):
        meshfilters.run_script(sphere(), fn)


def test_unknown_parameter_of_ours(tmp_path):
    fn = write(tmp_path, "p.mlx", DEDUP + '<filter name="Test Only: Count Selection">'
                                          '<Param name="min_cont" value="3" type="RichInt"/></filter>\n')
    with pytest.raises(ParameterError, match=r"script '.*p\.mlx', filter 2 'Test Only: Count Selection': "
                                             r"testonly_script_count_selection has no parameter 'min_cont'\. "
                                             r"Did you mean 'min_count'"):
        meshfilters.run_script(sphere(), fn)


@pytest.mark.parametrize("value, shown", [("abc", "'abc'"), ("-1", "-1"), ("2.5", "'2.5'")])
def test_bad_value_of_ours(tmp_path, value, shown):
    fn = write(tmp_path, "v.mlx", SMOOTH + '<filter name="Test Only: Count Selection">'
                                  f'<Param name="min_count" value="{value}" type="RichInt"/></filter>\n')
    ms = sphere()
    v0 = ms.current_mesh().vertex_matrix().copy()
    with pytest.raises(ParameterError, match=r"filter 2 'Test Only: Count Selection': The 'min_count' "
                                             r"parameter of testonly_script_count_selection must be an int"):
        meshfilters.run_script(ms, fn)
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), v0)


def test_bad_enum_value_of_ours(tmp_path):
    fn = write(tmp_path, "e.mlx", '<filter name="Test Only: Set Constant Attribute">'
                                  '<Param name="where" value="7" type="RichEnum"/></filter>\n')
    with pytest.raises(ParameterError, match=r"filter 1 .*'where' parameter .* among \{'all', 'selected'\}"):
        meshfilters.run_script(sphere(), fn)



def test_unknown_parameter_of_builtin(tmp_path):
    fn = write(tmp_path, "b.mlx", DEDUP + '<filter name="Conditional Vertex Selection">'
                                  '<Param name="condSelectt" value="x &gt; 0" type="RichString"/></filter>\n')
    with pytest.raises(ParameterError, match=r"filter 2 'Conditional Vertex Selection': "
                                             r"compute_selection_by_condition_per_vertex has no parameter "
                                             r"'condSelectt'\. Did you mean 'condselect'"):
        meshfilters.run_script(sphere(), fn)


def test_bad_value_of_builtin(tmp_path):
    fn = write(tmp_path, "bv.mlx", DEDUP + '<filter name="Laplacian Smooth">'
                                   '<Param name="stepSmoothNum" value="abc" type="RichInt"/></filter>\n')
    with pytest.raises(ParameterError, match=r"filter 2 'Laplacian Smooth': The 'stepSmoothNum' parameter of "
                                             r"apply_coord_laplacian_smoothing must be an int\. Got 'abc'"):
        meshfilters.run_script(sphere(), fn)


@pytest.mark.parametrize("attrs, allowed", [
    ('type="RichBool" value="maybe"', "a bool"),
    ('type="RichFloat" value="inf"', "a finite float"),
    ('type="RichDynamicFloat" value="120" min="0" max="100"', r"a float in the range \[0\.0, 100\.0\]"),
    ('type="RichEnum" value="7" enum_cardinality="2" enum_val0="a" enum_val1="b"', r"a str among \{'a', 'b'\}"),
    ('type="RichAbsPerc" value="x" min="0" max="1"', r"a length \(a float, pymeshlab\.PureValue"),
], ids=["bool", "float", "dynamic-float", "enum", "abs-perc"])
def test_builtin_values_checked_by_rich_type(tmp_path, attrs, allowed):
    """Each MeshLab Rich type is checked by the declaration params.mlx_param makes for it."""
    fn = write(tmp_path, "rt.mlx", f'<filter name="Taubin Smooth"><Param name="mu" {attrs}/></filter>\n')
    with pytest.raises(ParameterError, match=rf"filter 1 'Taubin Smooth': The 'mu' parameter of "
                                             rf"apply_coord_taubin_smoothing must be {allowed}.*\. Got "):
        meshfilters.run_script(sphere(), fn)


def test_unsupported_builtin_types_pass_unchecked_but_cannot_be_overridden(tmp_path):
    fn = tmp_path / "wb.mlx"
    mlx.write_script([mlx.builtin_step("apply_color_white_balance_per_vertex")], fn)
    assert mlx.read_script(fn).steps[0].param_attrs("color")["type"] == "RichColor"
    ms = sphere()
    ms.compute_color_by_function_per_vertex()
    meshfilters.run_script(ms, fn)
    with pytest.raises(ScriptError, match=r"override 'apply_color_white_balance_per_vertex.color': overriding a "
                                          r"RichColor Param \('color'\) is not supported"):
        meshfilters.run_script(ms, fn, overrides={"apply_color_white_balance_per_vertex.color": "1 0 0"})


# ---------------------------------------------------------------- overrides
def test_overrides(tmp_path):
    fn = write(tmp_path, "o.mlx", select("x > 0") + COUNT
               + '<filter name="Test Only: Set Constant Attribute"/>\n' + COUNT)
    ms = sphere()
    v = ms.current_mesh().vertex_matrix()
    res = meshfilters.run_script(ms, fn, overrides={
        "compute_selection_by_condition_per_vertex.condselect": "x > 0.5",  # built-in, python param name
        "testonly_script_count_selection.min_count": "2",                   # ours, text, both occurrences
        "Test Only: Set Constant Attribute.value": -4.0,                    # ours by display name, typed
        "testonly_script_set_attribute.attr_name": "ov_attr",
    })
    n = int(np.count_nonzero(v[:, 0] > 0.5))
    assert res[1]["selected_vertices"] == res[3]["selected_vertices"] == n
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_scalar_attribute_array("ov_attr"), -4.0)
    # MeshLab's Param name, any case
    ms = sphere()
    res = meshfilters.run_script(ms, fn, overrides={
        "compute_selection_by_condition_per_vertex.CONDSELECT": "x < -0.5"})
    assert res[1]["selected_vertices"] == int(np.count_nonzero(v[:, 0] < -0.5))


def test_percentage_override_of_builtin(tmp_path):
    ms = sphere()
    ms.create_sphere(radius=0.05)  # a small piece next to the unit sphere ...
    ms.generate_by_merging_visible_meshes()  # ... merged into one mesh, two components
    n0 = ms.current_mesh().vertex_number()
    step = mlx.builtin_step("meshing_remove_connected_component_by_diameter",
                            mincomponentdiag=pymeshlab.PureValue(0.0))
    fn = tmp_path / "pieces.mlx"
    mlx.write_script([step], fn)
    meshfilters.run_script(ms, fn)
    assert ms.current_mesh().vertex_number() == n0
    for value in (pymeshlab.PercentageValue(10), "10%", 0.2, pymeshlab.PureValue(0.2)):
        ms2 = pymeshlab.MeshSet()
        ms2.add_mesh(ms.current_mesh())
        meshfilters.run_script(ms2, fn, overrides={
            "meshing_remove_connected_component_by_diameter.mincomponentdiag": value})
        assert ms2.current_mesh().vertex_number() == 642, value



def test_bad_overrides(tmp_path):
    fn = write(tmp_path, "o.mlx", select("x > 0") + COUNT)
    ms = sphere()
    with pytest.raises(ScriptError, match=r"override 'meshing_remove_duplicate_vertices.x': the script has no "
                                          r"'meshing_remove_duplicate_vertices' filter"):
        meshfilters.run_script(ms, fn, overrides={"meshing_remove_duplicate_vertices.x": 1})
    with pytest.raises(ScriptError, match=r"override 'testonly_script_set_attribute.value': the script has no"):
        meshfilters.run_script(ms, fn, overrides={"testonly_script_set_attribute.value": 1.0})
    with pytest.raises(ScriptError, match=r"override 'nosuch_filter.x': unknown filter 'nosuch_filter'"):
        meshfilters.run_script(ms, fn, overrides={"nosuch_filter.x": 1})
    with pytest.raises(ScriptError, match="must be written 'filter.param'"):
        meshfilters.run_script(ms, fn, overrides={"min_count": 1})
    with pytest.raises(ParameterError, match=r"override 'testonly_script_count_selection.min_count': The "
                                             r"'min_count' parameter .* must be an int in the range"):
        meshfilters.run_script(ms, fn, overrides={"testonly_script_count_selection.min_count": -3})
    with pytest.raises(ParameterError, match=r"override 'testonly_script_count_selection.min_count'.*Got 'x'"):
        meshfilters.run_script(ms, fn, overrides={"testonly_script_count_selection.min_count": "x"})
    with pytest.raises(ParameterError, match=r"has no parameter 'min_cnt'"):
        meshfilters.run_script(ms, fn, overrides={"testonly_script_count_selection.min_cnt": 1})
    with pytest.raises(ParameterError, match=r"compute_selection_by_condition_per_vertex has no parameter 'cond'"):
        meshfilters.run_script(ms, fn, overrides={"compute_selection_by_condition_per_vertex.cond": "x > 0"})
    with pytest.raises(ParameterError, match=r"'condSelect' parameter .* must be a str"):
        meshfilters.run_script(ms, fn, overrides={"compute_selection_by_condition_per_vertex.condselect": 3})
    assert ms.current_mesh().selected_vertex_number() == 0  # nothing ran
    fn2 = tmp_path / "enum.mlx"
    mlx.write_script([mlx.builtin_step("compute_color_from_scalar_per_vertex")], fn2)
    with pytest.raises(ParameterError, match=r"'colorMap' parameter .* among \{'RGB', 'Viridis'"):
        meshfilters.run_script(ms, fn2, overrides={"compute_color_from_scalar_per_vertex.colormap": "Jet"})


def test_builtin_enum_and_bool_overrides(tmp_path):
    fn = tmp_path / "c.mlx"
    mlx.write_script([mlx.builtin_step("compute_scalar_by_function_per_vertex", q="x"),
                      mlx.builtin_step("compute_color_from_scalar_per_vertex", colormap="RGB",
                                       minval=-1.0, maxval=1.0)], fn)
    colours = []
    for cmap in ("RGB", "viridis", 2):
        ms = sphere()
        meshfilters.run_script(ms, fn, overrides={"compute_color_from_scalar_per_vertex.colormap": cmap,
                                                  "compute_scalar_by_function_per_vertex.normalize": "false"})
        colours.append(ms.current_mesh().vertex_color_matrix())
    assert not np.allclose(colours[0], colours[1])
    assert not np.allclose(colours[1], colours[2])


# ---------------------------------------------------------------- errors while running
def test_pymeshlab_failure_names_the_step(tmp_path):
    fn = write(tmp_path, "f.mlx", DEDUP + '<filter name="Colorize by vertex Quality"/>\n')
    with pytest.raises(ScriptError, match=r"^script '.*f\.mlx', filter 2 'Colorize by vertex Quality': "
                                          r".*does not have Vertex Quality"):
        meshfilters.run_script(sphere(), fn)


def test_our_failure_keeps_its_type_and_names_the_step(tmp_path):
    fn = write(tmp_path, "g.mlx", select("x > 2") + '<filter name="Test Only: Count Selection">'
                                  '<Param name="min_count" value="1" type="RichInt"/></filter>\n')
    with pytest.raises(FitError, match=r"filter 2 'Test Only: Count Selection': only 0 vertices"):
        meshfilters.run_script(sphere(), fn)


def test_empty_meshset_is_refused_not_crashed(tmp_path):
    fn = write(tmp_path, "e.mlx", DEDUP)
    with pytest.raises(InputError, match="filter 1 'Remove Duplicate Vertices': the MeshSet holds no mesh"):
        meshfilters.run_script(pymeshlab.MeshSet(), fn)
    # a creation filter may start from nothing
    fn = tmp_path / "create.mlx"
    mlx.write_script([mlx.builtin_step("create_sphere"), ("testonly_script_count_selection", {})], fn)
    ms = pymeshlab.MeshSet()
    res = meshfilters.run_script(ms, fn)
    assert res[1]["vertex_count"] == ms.current_mesh().vertex_number() > 0
    with pytest.raises(InputError, match="expected a pymeshlab.MeshSet"):
        meshfilters.run_script("not a meshset", fn)


# ---------------------------------------------------------------- files and bundled scripts
def test_script_file_errors(tmp_path):
    with pytest.raises(ScriptError, match="no such file"):
        meshfilters.run_script(sphere(), str(tmp_path / "missing.mlx"))
    bad = tmp_path / "bad.mlx"
    bad.write_text("<FilterScript><filter name='x'></FilterScript>")
    with pytest.raises(ScriptError, match="malformed XML: .*line 1"):
        meshfilters.run_script(sphere(), bad)


def test_bundled_scripts(tmp_path, monkeypatch):
    folder = tmp_path / "meshlab_scripts"
    folder.mkdir()
    write(folder, "clean.mlx", DEDUP + select("y > 0") + COUNT)
    write(folder, "other.mlx", COUNT)
    monkeypatch.setattr(script, "_bundled_dir", lambda: folder)
    assert list(script.bundled_scripts()) == ["clean", "other"]
    res = meshfilters.run_script(sphere(), "clean")
    assert res[2]["selected_vertices"] > 0
    with pytest.raises(ScriptError, match=r"unknown bundled script 'claen'\. Did you mean 'clean'\? "
                                          r"Bundled scripts: clean, other"):
        meshfilters.run_script(sphere(), "claen")
    with pytest.raises(ScriptError, match=r"script 'clean\.mlx', filter 3: unknown filter"):
        write(folder, "clean.mlx", DEDUP + select("y > 0") + '<filter name="Nope"/>\n')
        meshfilters.run_script(sphere(), "clean")


def test_bundled_folder_is_found():
    # the source tree's meshlab_scripts/ (or the installed package meshfilters.meshlab_scripts)
    folder = script._bundled_dir()
    assert folder is not None and folder.is_dir()


# ---------------------------------------------------------------- chains
def test_run_chain_mixed_names():
    ms = sphere()
    v = ms.current_mesh().vertex_matrix()
    seen = []
    res = meshfilters.run_chain(ms, [
        ("meshing_remove_duplicate_vertices", {}),
        ("compute_selection_by_condition_per_vertex", {"condselect": "z > 0.2"}),
        ("testonly_script_count_selection", {"min_count": 1}),
        ("Test Only: Set Constant Attribute", {"attr_name": "chain_attr", "value": 7.0}),
        ("meshing_remove_connected_component_by_diameter", {"mincomponentdiag": pymeshlab.PercentageValue(1)}),
        ("get_topological_measures", {}),
    ], progress=lambda name, secs: seen.append(name))
    assert res[2] == {"vertex_count": 642, "selected_vertices": int(np.count_nonzero(v[:, 2] > 0.2))}
    assert res[3] == {"vertices": 642}
    assert res[5]["vertices_number"] == 642 and res[5]["is_mesh_two_manifold"] is True
    assert res[0] == {} and len(seen) == 6
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_scalar_attribute_array("chain_attr"), 7.0)


def test_run_chain_checks_everything_first():
    ms = sphere()
    v0 = ms.current_mesh().vertex_matrix().copy()
    smooth = ("apply_coord_laplacian_smoothing", {"stepsmoothnum": 3})
    with pytest.raises(UnknownFilterError, match=r"chain step 2: unknown filter 'meshing_remove_duplicate_vertice'\. "
                                                 r"Did you mean 'meshing_remove_duplicate_vertices'"):
        meshfilters.run_chain(ms, [smooth, ("meshing_remove_duplicate_vertice", {})])
    with pytest.raises(ParameterError, match=r"chain step 2 'testonly_script_count_selection': "
                                             r"The 'min_count' parameter"):
        meshfilters.run_chain(ms, [smooth, ("testonly_script_count_selection", {"min_count": -1})])
    with pytest.raises(ParameterError, match=r"chain step 2 'apply_coord_taubin_smoothing': "
                                             r"apply_coord_taubin_smoothing has no parameter 'lambda'.*'lambda_'"):
        meshfilters.run_chain(ms, [smooth, ("apply_coord_taubin_smoothing", {"lambda": 0.5})])
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), v0)
    with pytest.raises(ScriptError, match=r"chain step 1 'compute_color_from_scalar_per_vertex': "
                                          r".*Vertex Quality"):
        meshfilters.run_chain(ms, [("compute_color_from_scalar_per_vertex", {})])


def test_save_chain_as_script_runs_the_same(tmp_path):
    chain = [
        ("compute_selection_by_condition_per_vertex", {"condselect": "(x > 0) && (z < 0)"}),
        ("testonly_script_count_selection", {}),
        ("testonly_script_set_attribute", {"attr_name": "saved", "value": 3.0, "where": "selected"}),
    ]
    fn = tmp_path / "chain.mlx"
    script.save_chain_as_script(chain, fn)
    ms_a, ms_b = sphere(), sphere()
    res_a = meshfilters.run_chain(ms_a, chain)
    res_b = meshfilters.run_script(ms_b, fn)
    assert res_a == res_b
    np.testing.assert_array_equal(ms_a.current_mesh().vertex_custom_scalar_attribute_array("saved"),
                                  ms_b.current_mesh().vertex_custom_scalar_attribute_array("saved"))
    with pytest.raises(UnknownFilterError, match="chain step 1: unknown filter 'nope'"):
        script.save_chain_as_script([("nope", {})], tmp_path / "x.mlx")
    assert not (tmp_path / "x.mlx").exists()


def test_unknown_builtin_param_refused_after_builtin_step(tmp_path):
    """Regression: builtin_step used to record a display name without parameter
    names, after which unknown Params of that built-in passed unchecked."""
    mlx.builtin_step("compute_selection_by_condition_per_vertex", condselect="x > 0")
    fn = write(tmp_path, "r.mlx", '<filter name="Conditional Vertex Selection">'
                                  '<Param name="condSelectt" value="x &gt; 0" type="RichString"/></filter>\n')
    with pytest.raises(ParameterError, match="has no parameter 'condSelectt'"):
        meshfilters.run_script(sphere(), fn)


def test_builtin_missing_from_the_catalogue_still_checked(tmp_path, monkeypatch):
    """A built-in the catalogue lacks (another pymeshlab) resolves by the rule and its
    Param names are checked against pymeshlab's own list."""
    cat = builtins._load()
    del cat.filters["compute_selection_by_condition_per_vertex"]
    del cat.by_display["Conditional Vertex Selection"]
    monkeypatch.setattr(builtins, "_CATALOGUE", cat)
    monkeypatch.setattr(builtins, "_LIVE_PARAMS", {})
    monkeypatch.setattr(builtins, "_LEARNED", {})
    fn = write(tmp_path, "ok.mlx", select("x > 0") + COUNT)
    assert meshfilters.run_script(sphere(), fn)[1]["selected_vertices"] > 0
    fn = write(tmp_path, "r.mlx", '<filter name="Conditional Vertex Selection">'
                                  '<Param name="condSelectt" value="x &gt; 0" type="RichString"/></filter>\n')
    with pytest.raises(ParameterError, match="has no parameter 'condSelectt'. Did you mean 'condselect'"):
        meshfilters.run_script(sphere(), fn)

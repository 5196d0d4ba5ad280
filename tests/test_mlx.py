"""Tests of meshfilters.mlx (safe reading, writing, which filter a name means) and of
the catalogue of MeshLab built-ins it relies on (meshfilters.builtins)."""
from __future__ import annotations

import json
import os
import time

import numpy as np
import pymeshlab
import pytest

from meshfilters import builtins, mlx, registry
from meshfilters.errors import ParameterError, ScriptError, UnknownFilterError
from meshfilters.params import Param

# ---------------------------------------------------------------- test-only filters
# Registered at import (guarded, so a re-import does not register twice); the
# testonly_ prefix marks them as not part of the suite.
if not registry.has("testonly_mlx_constant"):
    @registry.register(
        name="testonly_mlx_constant",
        display_name="Test Only MLX: Constant Attribute",
        description="Writes a constant per-vertex custom scalar attribute (tests only).",
        params=(
            Param("attr_name", "string", "testonly_mlx", "Attribute name."),
            Param("value", "float", 1.0, "The constant.", low=-1e6, high=1e6),
            Param("rings", "int", 2, "Unused int.", low=1, high=10),
            Param("where", "enum", "all", "Which vertices.", choices=("all", "selected")),
            Param("flag", "bool", False, "Unused bool."),
        ),
        returns=("vertices",),
    )
    def _testonly_mlx_constant(ms, attr_name, value, rings, where, flag):
        m = ms.current_mesh()
        m.add_vertex_custom_scalar_attribute(np.full(m.vertex_number(), value), attr_name)
        return {"vertices": m.vertex_number()}

if not registry.has("testonly_mlx_count"):
    @registry.register(
        name="testonly_mlx_count",
        display_name="Test Only MLX: Count",
        description="Counts vertices (tests only).",
        params=(Param("scale", "float", 1.0, "Unused float.", low=0.0, low_open=True),),
        returns=("vertex_count",),
    )
    def _testonly_mlx_count(ms, scale):
        return {"vertex_count": ms.current_mesh().vertex_number()}


# python name -> kwargs; applied in this order to a sphere, then saved by pymeshlab
APPLIED = [
    ("meshing_remove_duplicate_vertices", {}),
    ("meshing_remove_duplicate_faces", {}),
    ("meshing_remove_null_faces", {}),
    ("meshing_remove_unreferenced_vertices", {}),
    ("meshing_remove_connected_component_by_diameter", {}),
    ("meshing_remove_connected_component_by_face_number", {}),
    ("meshing_repair_non_manifold_edges", {}),
    ("meshing_repair_non_manifold_vertices", {}),
    ("meshing_re_orient_faces_coherently", {}),  # its name is not given by the rule
    ("compute_selection_by_condition_per_vertex", {"condselect": "x > 0"}),
    ("compute_selection_transfer_vertex_to_face", {}),
    ("apply_selection_dilatation", {}),
    ("apply_selection_erosion", {}),
    ("compute_normal_per_vertex", {}),
    ("compute_normal_per_face", {}),
    ("compute_scalar_by_function_per_vertex", {"q": "x"}),
    ("compute_color_from_scalar_per_vertex", {"colormap": "Viridis"}),
    ("compute_scalar_by_discrete_curvature_per_vertex", {}),
    ("apply_coord_taubin_smoothing", {}),
    ("set_selection_none", {}),
    ("meshing_close_holes", {}),
    ("compute_matrix_from_translation_rotation_scale", {"translationx": 0.5}),
    ("meshing_merge_close_vertices", {}),
    ("compute_scalar_transfer_vertex_to_face", {}),
    ("meshing_decimation_quadric_edge_collapse", {"targetfacenum": 600}),
]


@pytest.fixture(scope="module")
def pymeshlab_written(tmp_path_factory):
    """(python name, display name) pairs from a script pymeshlab itself wrote."""
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)
    ms.clear_filter_script()
    for name, kw in APPLIED:
        getattr(ms, name)(**kw)
    fn = tmp_path_factory.mktemp("written") / "applied.mlx"
    ms.save_filter_script(str(fn))
    script = mlx.read_script(fn)
    assert len(script.steps) == len(APPLIED)
    return [(name, step.display_name) for (name, _), step in zip(APPLIED, script.steps)], script


# ---------------------------------------------------------------- built-in names
def test_builtin_python_name_on_names_pymeshlab_writes(pymeshlab_written):
    pairs, _ = pymeshlab_written
    assert len(pairs) >= 10
    for python_name, display in pairs:
        assert builtins.python_name(display) == python_name, display
        assert builtins.display_name(python_name) == display
        target = mlx.resolve_filter(display, "here", by="display")
        assert not target.ours and target.python_name == python_name
    shown = dict(pairs)
    assert shown["meshing_remove_null_faces"] == "Remove Zero Area Faces"
    assert shown["compute_selection_by_condition_per_vertex"] == "Conditional Vertex Selection"
    assert shown["meshing_remove_connected_component_by_diameter"] == "Remove Isolated pieces (wrt Diameter)"


def test_builtin_python_name_is_exact():
    assert builtins.python_name("Remove Duplicate Vertices") == "meshing_remove_duplicate_vertices"
    # the rule ignores case, pymeshlab's script runner does not
    assert builtins.python_name("remove duplicate vertices") is None
    assert builtins.python_name("Foo Bar") is None
    assert builtins.python_name("Test Only MLX: Count") is None  # ours, not a built-in
    assert builtins.display_name("meshing_remove_null_faces") == "Remove Zero Area Faces"
    assert builtins.display_name("no_such_filter") is None


def test_resolve_filter_by_kind_of_name():
    ours = mlx.resolve_filter("Test Only MLX: Count", "here", by="display")
    assert ours.ours and ours.python_name == "testonly_mlx_count"
    assert mlx.resolve_filter("testonly_mlx_count", "here").spec is ours.spec
    assert mlx.resolve_filter("Remove Duplicate Vertices", "here", by="any").python_name == \
        "meshing_remove_duplicate_vertices"
    # a script names a built-in by its display name, a chain by its python name
    with pytest.raises(ScriptError, match=r"^script 's', filter 2: unknown filter 'meshing_remove_duplicate_vertices'"):
        mlx.resolve_filter("meshing_remove_duplicate_vertices", "script 's', filter 2", by="display",
                           error=ScriptError)
    with pytest.raises(UnknownFilterError, match=r"^step 1: unknown filter 'Remove Duplicate Vertices'\. "
                                                 r"Did you mean 'meshing_remove_duplicate_vertices'"):
        mlx.resolve_filter("Remove Duplicate Vertices", "step 1")


def test_hints_show_display_names_in_scripts_python_names_in_chains():
    assert "'Remove Duplicate Vertices'" in mlx.filter_hint("Remove Duplicate Vertice", "display")
    assert "'Remove Duplicate Vertices'" in mlx.filter_hint("remove duplicate vertices", "display")
    assert "'Test Only MLX: Count'" in mlx.filter_hint("Test Only MLX: Cout", "display")
    assert "'meshing_remove_duplicate_vertices'" in mlx.filter_hint("meshing_remove_duplicate_vertice")
    assert "'testonly_mlx_count'" in mlx.filter_hint("testonly_mlx_cout")
    assert mlx.filter_hint("qqqq zzzz") == ""


def test_python_param_name():
    assert builtins.python_param_name("condSelect") == "condselect"
    assert builtins.python_param_name("lambda") == "lambda_"
    assert "lambda_" in builtins.parameter_names("apply_coord_taubin_smoothing")


# ---------------------------------------------------------------- the catalogue
# built-ins whose catalogue record is checked against the installed pymeshlab: plain,
# with a Python keyword, an enum, an absolute/percentage length, a display name the
# rule cannot reach, a string
HANDFUL = ["meshing_remove_duplicate_vertices", "apply_coord_taubin_smoothing",
           "compute_color_from_scalar_per_vertex", "meshing_remove_connected_component_by_diameter",
           "meshing_re_orient_faces_coherently", "compute_selection_by_condition_per_vertex"]


def _shipped() -> dict:
    return json.loads(builtins.CATALOGUE_PATH.read_text(encoding="utf-8"))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the catalogue is made with os.fork")
def test_catalogue_matches_installed_pymeshlab_for_a_handful():
    shipped = _shipped()["filters"]
    for name in HANDFUL:
        assert builtins.probe(name) == shipped[name], f"{name}: run '{builtins.GENERATED_BY}'"
    taubin = {p[0]: p[1:] for p in shipped["apply_coord_taubin_smoothing"]["params"]}
    assert taubin["lambda_"] == ["lambda", "RichFloat"] and taubin["stepsmoothnum"] == ["stepSmoothNum", "RichInt"]


def test_catalogue_covers_the_installed_pymeshlab():
    """The same filters exactly when the catalogue was made for the installed pymeshlab; with another
    version the rest still holds (the rule covers names the catalogue lacks: tested below)."""
    data = _shipped()
    if data["pymeshlab"] == builtins.pymeshlab_version():
        assert set(data["filters"]) == set(pymeshlab.filter_list())
    assert data["generated_by"] == builtins.GENERATED_BY
    named = [r["display"] for r in data["filters"].values() if r["display"]]
    assert len(named) >= 200 and len(named) == len(set(named))  # display names are unique
    ms = builtins._probe_meshset("sphere")
    for name in ("meshing_close_holes", "compute_scalar_by_function_per_vertex", "generate_alpha_wrap"):
        assert builtins.parameter_names(name) == tuple(ms.filter_parameter_values(name)), name


def test_rule_never_names_another_filter():
    """The fallback for names the catalogue lacks is the rule: for every catalogued
    display name it gives that filter, or no installed filter at all."""
    reached = 0
    for name, rec in _shipped()["filters"].items():
        if rec["display"]:
            form = builtins.rule_name(rec["display"])
            got = builtins._keys().get(form, form)
            assert got == name or got not in builtins.installed(), (rec["display"], got)
            reached += got == name
    assert reached >= 200


def test_catalogue_text_round_trip(tmp_path):
    data = {"generated_by": builtins.GENERATED_BY, "pymeshlab": "0.test",
            "filters": {n: _shipped()["filters"][n] for n in HANDFUL}}
    text = builtins.catalogue_text(data)
    assert json.loads(text) == data
    assert len(text.splitlines()) == len(HANDFUL) + 6  # one filter a line
    path = tmp_path / "cat.json"
    path.write_text(text)
    cat = builtins._load(path)
    assert cat.version == "0.test" and set(cat.filters) == set(HANDFUL)
    assert cat.by_display["Taubin Smooth"] == "apply_coord_taubin_smoothing"
    assert builtins._load(tmp_path / "missing.json").filters == {}


def test_names_are_looked_up_without_probing(monkeypatch):
    """Nothing is applied or forked at run time: the catalogue answers."""
    def refuse(*args, **kwargs):
        raise AssertionError("probed at run time")

    monkeypatch.setattr(os, "fork", refuse)
    monkeypatch.setattr(builtins, "probe", refuse)
    monkeypatch.setattr(builtins, "_live_parameter_names", refuse)
    assert builtins.python_name("Re-Orient all faces coherently") == "meshing_re_orient_faces_coherently"
    assert builtins.parameter_names("meshing_remove_connected_component_by_diameter") == \
        ("mincomponentdiag", "removeunref")
    assert mlx.filter_hint("Remove Duplicate Vertice", "display")


@pytest.fixture
def catalogue_without(monkeypatch):
    """``catalogue_without(names, version=None)``: the shipped catalogue less ``names``,
    claiming to be made for ``version`` (default: the installed pymeshlab)."""
    def make(names, version=None):
        cat = builtins._load()
        for n in names:
            cat.filters.pop(n)
        cat.by_display = {d: n for d, n in cat.by_display.items() if n not in names}
        cat.version = version or builtins.pymeshlab_version()
        monkeypatch.setattr(builtins, "_CATALOGUE", cat)
        monkeypatch.setattr(builtins, "_LIVE_PARAMS", {})
        monkeypatch.setattr(builtins, "_LEARNED", {})
        return cat

    return make


def test_fallback_for_a_filter_missing_from_the_catalogue(catalogue_without):
    shipped = builtins.parameter_names("meshing_remove_connected_component_by_diameter")
    catalogue_without(["meshing_remove_connected_component_by_diameter", "meshing_re_orient_faces_coherently"])
    # the rule reaches the first, with its parameter names from pymeshlab itself
    assert builtins.python_name("Remove Isolated pieces (wrt Diameter)") == \
        "meshing_remove_connected_component_by_diameter"
    assert builtins.parameter_names("meshing_remove_connected_component_by_diameter") == shipped
    assert builtins.display_name("meshing_remove_connected_component_by_diameter") is None
    # ... not the second: its python name is no keys.txt target
    assert builtins.python_name("Re-Orient all faces coherently") is None
    # a name pymeshlab writes is learned for the session
    step = mlx.builtin_step("meshing_re_orient_faces_coherently")
    assert builtins.python_name(step.display_name) == "meshing_re_orient_faces_coherently"


def test_fallback_for_another_pymeshlab_version(catalogue_without):
    catalogue_without([], version="1999.1")
    assert "made for pymeshlab 1999.1" in builtins.catalogue_note()
    assert builtins.python_name("Remove Duplicate Vertices") == "meshing_remove_duplicate_vertices"
    # display names may have changed since the catalogue was made: the rule decides
    assert builtins.python_name("remove duplicate vertices") == "meshing_remove_duplicate_vertices"
    with pytest.raises(ScriptError, match=r"unknown filter 'Foo Bar'\..*made for pymeshlab 1999\.1"):
        mlx.resolve_filter("Foo Bar", "script 's', filter 1", by="display", error=ScriptError)
    catalogue_without([])
    assert builtins.catalogue_note() == ""


# ---------------------------------------------------------------- reading
MESHLAB_TEXT = """<!DOCTYPE FilterScript>
<FilterScript>
 <filter name="Remove Duplicate Vertices"/>
 <!-- a comment -->
 <filter name="Conditional Vertex Selection">
  <Param value="(x &gt; 0) &amp;&amp; (y &lt; 0.5)" type="RichString" name="condSelect" tooltip="t" description="d"/>
 </filter>
 <filter name="Test Only MLX: Count">
  <Param name="scale" type="RichFloat" value="2.5"/>
 </filter>
</FilterScript>
"""


def test_read_meshlab_text_and_file(tmp_path):
    s = mlx.read_script(MESHLAB_TEXT)
    assert s.source == "<string>"
    assert [st.display_name for st in s.steps] == [
        "Remove Duplicate Vertices", "Conditional Vertex Selection", "Test Only MLX: Count"]
    assert [st.position for st in s.steps] == [1, 2, 3]
    assert s.steps[0].params == []
    assert s.steps[1].param_attrs("condSelect")["value"] == "(x > 0) && (y < 0.5)"
    fn = tmp_path / "s.mlx"
    fn.write_text(MESHLAB_TEXT)
    s2 = mlx.read_script(fn)
    assert s2.source == str(fn)
    assert s2.steps == s.steps
    assert mlx.read_script(MESHLAB_TEXT.encode()).steps == s.steps


def test_read_pymeshlab_written_script(pymeshlab_written):
    _, script = pymeshlab_written
    step = script.steps[[n for n, _ in APPLIED].index("compute_color_from_scalar_per_vertex")]
    cmap = step.param_attrs("colorMap")
    assert cmap["type"] == "RichEnum" and cmap["enum_val" + cmap["value"]] == "Viridis"


def test_refuses_billion_laughs(tmp_path):
    lol = "".join(f'<!ENTITY lol{i} "{"&lol%d;" % (i - 1) * 10}">' for i in range(1, 10))
    text = ('<?xml version="1.0"?>\n<!DOCTYPE FilterScript [<!ENTITY lol0 "lol">' + lol + "]>\n"
            "<FilterScript><filter name=\"&lol9;\"/></FilterScript>\n")
    fn = tmp_path / "bomb.mlx"
    fn.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ScriptError, match=r"script '.*bomb\.mlx': refused: the XML declares entities"):
        mlx.read_script(fn)
    assert time.perf_counter() - t0 < 1.0


def test_refuses_external_entity(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    text = (f'<?xml version="1.0"?>\n<!DOCTYPE FilterScript [<!ENTITY xxe SYSTEM "file://{secret}">]>\n'
            '<FilterScript><filter name="&xxe;"/></FilterScript>\n')
    fn = tmp_path / "xxe.mlx"
    fn.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ScriptError, match="refused") as info:
        mlx.read_script(fn)
    assert time.perf_counter() - t0 < 1.0
    assert "TOPSECRET" not in str(info.value)
    # a parameter entity pointing outside is refused too
    text2 = (f'<?xml version="1.0"?>\n<!DOCTYPE FilterScript [<!ENTITY % p SYSTEM "file://{secret}"> %p;]>\n'
             "<FilterScript/>\n")
    with pytest.raises(ScriptError, match="refused"):
        mlx.read_script(text2)


def test_malformed_xml_names_the_line(tmp_path):
    fn = tmp_path / "bad.mlx"
    fn.write_text('<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name="A">\n</FilterScript>\n')
    with pytest.raises(ScriptError, match=r"bad\.mlx': malformed XML: .*line 4"):
        mlx.read_script(fn)


def test_wrong_root_and_structure():
    with pytest.raises(ScriptError, match=r"root element is <Foo>, expected <FilterScript>"):
        mlx.read_script("<Foo/>")
    with pytest.raises(ScriptError, match="filter 2: unexpected element <Bar>"):
        mlx.read_script('<FilterScript><filter name="A"/><Bar/></FilterScript>')
    with pytest.raises(ScriptError, match="filter 1: <filter> has no name"):
        mlx.read_script("<FilterScript><filter/></FilterScript>")
    with pytest.raises(ScriptError, match="filter 1 'A': a <Param> has no name"):
        mlx.read_script('<FilterScript><filter name="A"><Param value="1"/></filter></FilterScript>')
    with pytest.raises(ScriptError, match="filter 1 'A': Param 'x' is given twice"):
        mlx.read_script('<FilterScript><filter name="A"><Param name="x"/><Param name="x"/></filter></FilterScript>')
    with pytest.raises(ScriptError, match="xmlfilter"):
        mlx.read_script('<FilterScript><xmlfilter name="A"/></FilterScript>')


def test_missing_file_directory_and_size_limit(tmp_path):
    with pytest.raises(ScriptError, match=r"script '.*nope\.mlx': no such file"):
        mlx.read_script(tmp_path / "nope.mlx")
    with pytest.raises(ScriptError, match="is a directory"):
        mlx.read_script(tmp_path)
    big = tmp_path / "big.mlx"
    with open(big, "wb") as fh:
        fh.write(b"<FilterScript>")
        fh.truncate(mlx.MAX_SCRIPT_BYTES + 1)
    t0 = time.perf_counter()
    with pytest.raises(ScriptError, match="10 MB limit"):
        mlx.read_script(big)
    assert time.perf_counter() - t0 < 1.0


# ---------------------------------------------------------------- writing
def test_our_step_to_xml():
    spec = registry.get("testonly_mlx_constant")
    elem = mlx.our_step_to_xml(spec, {"value": 2.5, "where": "selected"})
    assert elem.tag == "filter" and elem.get("name") == "Test Only MLX: Constant Attribute"
    params = {p.get("name"): dict(p.attrib) for p in elem}
    assert list(params) == ["attr_name", "value", "rings", "where", "flag"]
    assert params["value"]["type"] == "RichFloat" and float(params["value"]["value"]) == 2.5
    assert params["where"]["type"] == "RichEnum" and params["where"]["value"] == "1"
    assert params["rings"]["value"] == "2"  # default
    with pytest.raises(ParameterError, match="'rings' parameter"):
        mlx.our_step_to_xml(spec, {"rings": 0})


def test_builtin_step_uses_meshlab_params():
    step = mlx.builtin_step("meshing_remove_connected_component_by_diameter",
                            mincomponentdiag=pymeshlab.PercentageValue(5))
    assert step.display_name == "Remove Isolated pieces (wrt Diameter)"
    attrs = step.param_attrs("MinComponentDiag")
    assert attrs["type"] == "RichAbsPerc"
    # absolute for the probe sphere (diagonal 3.4641): 5 % is 0.173205
    assert float(attrs["value"]) == pytest.approx(0.05 * 2 * np.sqrt(3), rel=1e-5)
    pure = mlx.builtin_step("meshing_remove_connected_component_by_diameter",
                            mincomponentdiag=pymeshlab.PureValue(0.25))
    assert float(pure.param_attrs("MinComponentDiag")["value"]) == pytest.approx(0.25)
    big = pymeshlab.MeshSet()
    big.create_sphere(radius=10.0)
    on_big = mlx.builtin_step("meshing_remove_connected_component_by_diameter", probe_mesh=big,
                              mincomponentdiag=pymeshlab.PercentageValue(5))
    assert float(on_big.param_attrs("MinComponentDiag")["value"]) == pytest.approx(1.73205, rel=1e-5)
    assert big.current_mesh().vertex_number() > 0  # probe mesh untouched
    enum = mlx.builtin_step("compute_color_from_scalar_per_vertex", colormap="Plasma")
    cm = enum.param_attrs("colorMap")
    assert cm["type"] == "RichEnum" and cm["enum_val" + cm["value"]] == "Plasma"


def test_builtin_step_errors():
    with pytest.raises(UnknownFilterError, match="meshing_remove_duplicate_vertice"):
        mlx.builtin_step("meshing_remove_duplicate_vertice")
    with pytest.raises(ParameterError, match="builtin_step meshing_remove_duplicate_vertices"):
        mlx.builtin_step("meshing_remove_duplicate_vertices", nosuchparam=1)


def test_write_read_round_trip(tmp_path):
    b1 = mlx.builtin_step("meshing_remove_duplicate_vertices")
    b2 = mlx.builtin_step("compute_selection_by_condition_per_vertex", condselect="(x > 0) && (y < 0.5)")
    b3 = mlx.builtin_step("meshing_remove_connected_component_by_diameter",
                          mincomponentdiag=pymeshlab.PercentageValue(2))
    ours1 = ("testonly_mlx_constant", {"attr_name": "a<b>&\"c\"", "value": -3.25, "where": "selected",
                                       "flag": True})
    ours2 = ("Test Only MLX: Count", {"scale": 1e-7})
    fn = tmp_path / "mixed.mlx"
    mlx.write_script([b1, ours1, b2, ours2, b3], fn)
    text = fn.read_text()
    assert text.startswith(f"<!DOCTYPE FilterScript>\n<!-- {mlx.OURS_NOTE} -->\n<FilterScript>")  # ours inside
    assert [p.name for p in tmp_path.iterdir()] == ["mixed.mlx"]  # no temporary file left
    back = mlx.read_script(fn)
    assert [s.display_name for s in back.steps] == [
        "Remove Duplicate Vertices", "Test Only MLX: Constant Attribute", "Conditional Vertex Selection",
        "Test Only MLX: Count", "Remove Isolated pieces (wrt Diameter)"]
    for orig, got in zip([b1, b2, b3], [back.steps[0], back.steps[2], back.steps[4]]):
        assert got.params == orig.params
    spec = registry.get("testonly_mlx_constant")
    values = {a["name"]: spec.param(a["name"]).from_mlx_attrs(spec.name, a) for a in back.steps[1].params}
    assert values == {"attr_name": 'a<b>&"c"', "value": -3.25, "rings": 2, "where": "selected", "flag": True}
    scale = registry.get("testonly_mlx_count").param("scale")
    assert scale.from_mlx_attrs("x", back.steps[3].param_attrs("scale")) == 1e-7
    # writing what was read gives the same text
    fn2 = tmp_path / "again.mlx"
    mlx.write_script(back.steps, fn2)
    assert fn2.read_text() == text


def test_write_script_refuses_unknown_and_keeps_old_file(tmp_path):
    fn = tmp_path / "s.mlx"
    fn.write_text("old")
    with pytest.raises(UnknownFilterError, match=r"step 2: unknown filter 'nosuch_filter'"):
        mlx.write_script([("testonly_mlx_count", {}), ("nosuch_filter", {})], fn)
    assert fn.read_text() == "old"
    with pytest.raises(ParameterError, match=r"step 1 'testonly_mlx_count'.*'scale'"):
        mlx.write_script([("testonly_mlx_count", {"scale": 0.0})], fn)
    mlx.write_script([], fn)
    assert mlx.read_script(fn).steps == []


def test_a_script_with_our_filters_says_so_and_its_meshlab_part_is_meshlab_s_alone():
    """A script holding our filters carries OURS_NOTE after its DOCTYPE (and still
    reads back); its MeshLab part keeps the built-ins, in order, without the note;
    a built-in-only script has no note.  Both bundled scripts start with it."""
    from meshfilters.script import bundled_scripts, load_script

    chain = [mlx.builtin_step("meshing_remove_duplicate_vertices"),
             ("compute_scalar_by_planarity_per_vertex", {"rings": 1}),
             mlx.builtin_step("meshing_remove_unreferenced_vertices")]
    text = mlx.script_text(chain)
    assert text.splitlines()[1] == f"<!-- {mlx.OURS_NOTE} -->" and "--" not in mlx.OURS_NOTE
    assert [s.display_name for s in mlx.read_script(text).steps][1] == "Relief: Per Vertex Planarity"
    part = mlx.script_text(chain, meshlab_only=True)
    assert "<!--" not in part
    assert [s.display_name for s in mlx.read_script(part).steps] == ["Remove Duplicate Vertices",
                                                                     "Remove Unreferenced Vertices"]
    bundled = bundled_scripts()
    assert {"relief", "relief_from_quality"} <= set(bundled)
    for name, resource in bundled.items():
        assert resource.read_text(encoding="utf-8").splitlines()[1] == f"<!-- {mlx.OURS_NOTE} -->"
        assert len(load_script(name).steps) > 5

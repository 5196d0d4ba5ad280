"""Tests of meshfilters.mlx: safe reading, writing, built-in display names."""
from __future__ import annotations

import time

import numpy as np
import pymeshlab
import pytest

from meshfilters import mlx, registry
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


@pytest.fixture(scope="module", autouse=True)
def _cache_dir(tmp_path_factory):
    """Keep the probe cache of built-in names inside pytest's temporary folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MESHFILTERS_CACHE_DIR", str(tmp_path_factory.mktemp("mf-cache")))
        yield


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
    mlx.resolve_builtin_names([d for _, d in pairs])  # one probe run for all (a cold cache is slow)
    for python_name, display in pairs:
        assert mlx.builtin_python_name(display) == python_name, display
    shown = dict(pairs)
    assert shown["meshing_remove_null_faces"] == "Remove Zero Area Faces"
    assert shown["compute_selection_by_condition_per_vertex"] == "Conditional Vertex Selection"
    assert shown["meshing_remove_connected_component_by_diameter"] == "Remove Isolated pieces (wrt Diameter)"


def test_builtin_python_name_batch_agrees(pymeshlab_written):
    pairs, _ = pymeshlab_written
    got = mlx.resolve_builtin_names([d for _, d in pairs])
    assert got == {d: p for p, d in pairs}


def test_builtin_python_name_is_exact():
    assert mlx.builtin_python_name("Remove Duplicate Vertices") == "meshing_remove_duplicate_vertices"
    # the rule ignores case, pymeshlab's script runner does not
    assert mlx.builtin_python_name("remove duplicate vertices") is None
    assert mlx.builtin_python_name("Foo Bar") is None
    assert mlx.builtin_python_name("Test Only MLX: Count") is None  # ours, not a built-in
    assert mlx.builtin_display_name("meshing_remove_null_faces") == "Remove Zero Area Faces"


def test_suggestions_use_display_names():
    assert "Remove Duplicate Vertices" in mlx.suggest_filters("Remove Duplicate Vertice")
    assert "Remove Duplicate Vertices" in mlx.suggest_filters("remove duplicate vertices")
    assert "Test Only MLX: Count" in mlx.suggest_filters("Test Only MLX: Cout")


def test_python_param_name():
    assert mlx.python_param_name("condSelect") == "condselect"
    assert mlx.python_param_name("lambda") == "lambda_"
    assert "lambda_" in mlx.builtin_parameter_names("apply_coord_taubin_smoothing")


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
    assert text.startswith("<!DOCTYPE FilterScript>\n<FilterScript>")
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


def test_probe_result_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("MESHFILTERS_CACHE_DIR", str(tmp_path))
    mlx._PROBED.pop("meshing_remove_duplicate_faces", None)  # force a fresh probe
    assert mlx.builtin_display_name("meshing_remove_duplicate_faces") == "Remove Duplicate Faces"
    files = [p for p in tmp_path.iterdir() if p.name.startswith("builtin-filters-pymeshlab-")]
    assert len(files) == 1
    assert '"Remove Duplicate Faces"' in files[0].read_text()

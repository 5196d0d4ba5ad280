"""Tests for meshfilters.study: the paper's Fig. 3 ground-truth study on tiny grids."""
import json
import math

import numpy as np
import pytest

from meshfilters.errors import ParameterError
from meshfilters.study import format_mm, format_tables, gamma_control_study, main, output_stem, plot_study, study_json

NETS = (6, 12)
GAMMAS = (1e-4, 1e-2)
CELL_TABLES = ("eps_B_data", "eps_B_true", "eps_I", "eps_I_max", "fit_seconds", "measure_seconds")


@pytest.fixture(scope="module")
def tiny():
    """Noiseless cylinder, 15k vertices, 2 nets x 2 gammas (~1 s)."""
    return gamma_control_study("cylinder", noise=0.0, n_vertices=15_000, gammas=GAMMAS, nets=NETS, seed=0)


def test_tables_have_the_grid_shape_and_are_finite(tiny):
    assert tiny["nets"] == list(NETS) and tiny["gammas"] == list(GAMMAS)
    for key in CELL_TABLES:
        a = np.asarray(tiny[key], dtype=np.float64)
        assert a.shape == (len(NETS), len(GAMMAS)), key
        assert np.all(np.isfinite(a)) and np.all(a >= 0), key
    assert tiny["errors"] == [[None, None], [None, None]]
    assert tiny["foot_unconverged"] == [[0, 0], [0, 0]]
    assert len(tiny["zero_weakness"]) == len(NETS)
    assert tiny["n_fit"] + tiny["n_ignore"] == tiny["n_vertices"]
    assert 0.03 * tiny["n_vertices"] < tiny["n_ignore"] < 0.15 * tiny["n_vertices"]
    for key in ("eps_I", "eps_B_true", "eps_B_data"):
        assert all(g in GAMMAS for g in tiny["best_gamma"][key])


def test_noiseless_data_residual_equals_true_eps_B(tiny):
    assert tiny["eps_B_data"] == tiny["eps_B_true"]


def test_noiseless_cylinder_ignore_area_is_recovered(tiny):
    # 12x12, gamma 1e-2 (measured ~0.011 mm); the paper reports 0.03 mm on its noisy cylinder
    eps_i = tiny["eps_I"][NETS.index(12)][GAMMAS.index(1e-2)]
    assert eps_i < 0.05
    # a mean is below the max, and both are far below the 120 x 77 mm patch
    assert np.all(np.asarray(tiny["eps_I"]) <= np.asarray(tiny["eps_I_max"]))
    assert np.max(tiny["eps_I_max"]) < 0.2


def test_noise_floor_of_the_data_residual():
    """With noise sigma (depth noise along the normal, the synthetic default) the data
    residual is ~ E|N(0, sigma)| = sigma sqrt(2/pi), while the true-surface eps_B stays
    well below it."""
    sigma = 0.08
    r = gamma_control_study("plane", noise=sigma, n_vertices=15_000, gammas=(1e-3,), nets=(8,), seed=3)
    floor = sigma * math.sqrt(2.0 / math.pi)
    assert 0.9 * floor < r["eps_B_data"][0][0] < 1.1 * floor
    assert r["eps_B_true"][0][0] < 0.25 * floor


def test_singular_cell_is_nan_and_the_study_goes_on():
    # 34x34 over the ignore hole has control points without data: gamma = 0 is singular
    r = gamma_control_study("cylinder", noise=0.0, n_vertices=15_000, gammas=(0.0, 1e-3), nets=(34,), seed=0)
    assert r["zero_weakness"][0] > 0
    assert math.isnan(r["eps_I"][0][0]) and math.isnan(r["eps_B_data"][0][0])
    assert "singular" in r["errors"][0][0]
    assert math.isfinite(r["eps_I"][0][1]) and r["errors"][0][1] is None
    assert r["best_gamma"]["eps_I"] == [1e-3]
    text = format_tables(r)
    assert "fail" in text and "1 fit(s) failed" in text
    loaded = json.loads(study_json(r))  # strict JSON: NaN -> null
    assert loaded["eps_I"][0][0] is None
    assert format_tables(loaded) == text


def test_format_tables_contains_every_number(tiny):
    text = format_tables(tiny)
    for key in ("eps_B_data", "eps_B_true", "eps_I"):
        for row in tiny[key]:
            for v in row:
                assert format_mm(v) in text
    for n in NETS:
        assert f"{n}x{n}" in text
    assert "1e-04" in text and "1e-02" in text
    assert format_mm(float("nan")) == "fail" and format_mm(None) == "fail"
    assert format_mm(0.0312345) == "0.0312"


def test_plot_study_writes_a_png(tiny, tmp_path):
    path = tmp_path / "fig3.png"
    assert plot_study(tiny, path) == str(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["fig3.png"]  # no temporary file left behind


def test_main_writes_json_and_png(tmp_path, capsys):
    rc = main(["--background", "dome", "--noise", "0.05", "--n-vertices", "8000", "--nets", "6",
               "--gammas", "1e-3", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    stem = tmp_path / output_stem("dome", 0.05)
    assert stem.name == "study_dome_0.05"
    data = json.loads((tmp_path / f"{stem.name}.json").read_text())
    assert data["background"] == "dome" and data["nets"] == [6]
    assert (tmp_path / f"{stem.name}.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / f"{stem.name}.txt").read_text().strip() == format_tables(data)
    out = capsys.readouterr().out
    assert format_mm(data["eps_I"][0][0]) in out


@pytest.mark.parametrize("argv", [["--background", "sphere"], ["--nets", "6,x"], ["--gammas", "-1"]])
def test_main_errors_are_one_line(argv, tmp_path, capsys):
    rc = main(argv + ["--out", str(tmp_path), "--quiet", "--n-vertices", "2000"])
    assert rc in (1, 2)
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error" in err
    assert list(tmp_path.iterdir()) == []


def test_bad_parameters_are_rejected():
    with pytest.raises(ParameterError, match="background"):
        gamma_control_study("sphere")
    with pytest.raises(ParameterError, match="gamma"):
        gamma_control_study(gammas=(float("nan"),))
    with pytest.raises(ParameterError, match="net"):
        gamma_control_study(nets=(3,))
    with pytest.raises(ParameterError, match="noise"):
        gamma_control_study(noise=-0.1)

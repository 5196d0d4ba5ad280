"""``meshfilters batch``: many scans on worker processes or a dask cluster,
the same bytes as ``run``, failures reported while the rest go on, and
outputs that concurrent batches cannot mix up."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from meshfilters import synthetic
from meshfilters.batch import SUMMARY_NAME, expand_inputs, output_paths
from meshfilters.errors import InputError

from test_cli import assert_one_line_error, cli, cli_env, sha

N_VERTICES = 8000


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Three small ground-truth scans, a broken file, and `run`'s output of each good scan."""
    d = tmp_path_factory.mktemp("batch_in")
    for seed, bg in enumerate(("plane", "cylinder", "dome")):
        synthetic.save_scan(synthetic.make_scan(bg, "figure", N_VERTICES, 0.08, seed), d / f"s{seed}.ply")
    (d / "broken.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nend_header\n\x00")
    ref = tmp_path_factory.mktemp("batch_ref")
    for i in range(3):
        r = cli("run", "relief", d / f"s{i}.ply", ref / f"s{i}.ply", "--quiet", cwd=d)
        assert r.returncode == 0, r.stderr
    return d, ref


def _outputs(folder):
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


def test_a_batch_writes_the_bytes_run_writes_and_reports_a_failed_scan(scans, tmp_path):
    d, ref = scans
    r = cli("batch", "relief", d / "s*.ply", d / "broken.ply", "--out-dir", tmp_path, "--jobs", 2, "--quiet", cwd=d,
            timeout=300)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert "1 of 4 scans failed" in r.stderr
    for i in range(3):
        assert sha(tmp_path / f"s{i}.ply") == sha(ref / f"s{i}.ply")
    assert _outputs(tmp_path) == [SUMMARY_NAME, "s0.ply", "s1.ply", "s2.ply"]  # nothing for the broken file
    summary = {row["input"].rsplit("/", 1)[-1]: row for row in json.loads((tmp_path / SUMMARY_NAME).read_text())}
    assert summary["broken.ply"]["status"] == "failed" and "broken.ply" in summary["broken.ply"]["error"]
    assert all(summary[f"s{i}.ply"]["status"] == "ok" and 0.02 < summary[f"s{i}.ply"]["relief_share"] < 0.3
               and summary[f"s{i}.ply"]["sign"] == "raised" and not summary[f"s{i}.ply"]["sign_guessed"]
               for i in range(3))  # read from the heights, no guess
    table = r.stdout.splitlines()
    assert table[0].startswith("| scan | status") and "| sign |" in table[0] and len(table) == 6
    assert any(line.startswith("| broken.ply | failed: ") for line in table)


def test_two_batches_into_one_folder_leave_whole_files(scans, tmp_path):
    """Both batches write every output (atomically: temp file + rename); each
    file is whole and is the bytes of `run`, and no temporary file is left."""
    d, ref = scans
    env_cmd = [sys.executable, "-m", "meshfilters.cli", "batch", "relief", str(d / "s0.ply"), str(d / "s1.ply"),
               "--out-dir", str(tmp_path), "--jobs", "1", "--quiet"]
    procs = [subprocess.Popen(env_cmd, cwd=d, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    for p in procs:
        p.communicate(timeout=300)
        assert p.returncode == 0
    assert _outputs(tmp_path) == [SUMMARY_NAME, "s0.ply", "s1.ply"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    for i in range(2):
        assert sha(tmp_path / f"s{i}.ply") == sha(ref / f"s{i}.ply")


def test_inputs_are_files_folders_and_patterns(scans):
    d, _ = scans
    files = expand_inputs([str(d / "s1.ply"), str(d), str(d / "s*.ply")])
    assert [f.rsplit("/", 1)[-1] for f in files] == ["s1.ply", "broken.ply", "s0.ply", "s2.ply"]
    with pytest.raises(InputError, match="not a file, a folder or a pattern"):
        expand_inputs([str(d / "nothing*.obj")])


def test_two_inputs_of_one_name_are_refused(tmp_path, scans):
    d, _ = scans
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "s0.ply").write_bytes((d / "s0.ply").read_bytes())
    with pytest.raises(InputError, match="would both write"):
        output_paths([str(d / "s0.ply"), str(tmp_path / "other" / "s0.ply")], str(tmp_path))


@pytest.mark.parametrize("args, needles", [
    (("--out-dir", "missing_dir"), ("missing_dir", "does not exist")),
    (("--out-dir", ".", "--jobs", "0"), ("--jobs", ">= 1")),
    (("--out-dir", ".", "--set", "nofilter.x=1"), ("nofilter",)),
])
def test_bad_batch_arguments_are_one_line_errors(scans, args, needles):
    d, _ = scans
    r = cli("batch", "relief", d / "s0.ply", *args, cwd=d)
    assert_one_line_error(r, *needles)


def test_a_batch_runs_on_a_dask_cluster(scans, tmp_path):
    """The same scans on a local dask.distributed cluster: the same bytes."""
    distributed = pytest.importorskip("distributed")
    d, ref = scans
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        r = cli("batch", "relief", d / "s0.ply", d / "s2.ply", "--out-dir", tmp_path, "--scheduler",
                lc.scheduler_address, "--quiet", cwd=d, timeout=300)
    assert r.returncode == 0, r.stderr
    for i in (0, 2):
        assert sha(tmp_path / f"s{i}.ply") == sha(ref / f"s{i}.ply")


def test_no_scheduler_at_the_address_is_a_one_line_error(scans, tmp_path):
    pytest.importorskip("distributed")
    d, _ = scans
    r = cli("batch", "relief", d / "s0.ply", "--out-dir", tmp_path, "--scheduler", "tcp://127.0.0.1:9", cwd=d,
            timeout=120)
    assert_one_line_error(r, "tcp://127.0.0.1:9")


def test_a_batch_stopped_half_way_leaves_whole_outputs(scans, tmp_path):
    """Ctrl-C (SIGINT to the batch) once the first scan is written: the scans
    not started are dropped, every output there is whole (the bytes of
    `run`), and no temporary file is left."""
    import signal
    import time

    d, ref = scans
    cmd = [sys.executable, "-m", "meshfilters.cli", "batch", "relief", *(str(d / f"s{i}.ply") for i in range(3)),
           "--out-dir", str(tmp_path), "--jobs", "1", "--quiet"]
    p = subprocess.Popen(cmd, cwd=d, env=cli_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and p.poll() is None and not (tmp_path / "s0.ply").exists():
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=180)
    assert p.returncode == 130 and "Traceback" not in err, err
    names = _outputs(tmp_path)
    assert "s0.ply" in names and len(names) < 3 and not [n for n in names if n.startswith(".")]
    for name in names:
        assert sha(tmp_path / name) == sha(ref / name)


def test_the_summary_says_where_the_sign_was_a_guess():
    """The coarse step's sign in the summary, '(guessed)' where it came for want of evidence."""
    from meshfilters.batch import ScanResult, sign_read, summary_table

    coarse = {"selected": 10, "sign": -1, "sign_guessed": False}
    assert sign_read([{"eps_B": 0.01}]) == ("", False)  # no coarse step
    assert sign_read([coarse, {"eps_B": 0.01}]) == ("engraved", False)
    assert sign_read([dict(coarse, sign=1, sign_guessed=True), {"eps_B": 0.01}]) == ("raised", True)
    row = summary_table([ScanResult("a/s.ply", "o/s.ply", "ok", 100, 0.5, 0.01, 1.0, "", "raised", True)])
    assert row.splitlines()[-1].startswith("| s.ply | ok | 100 | 0.500 | raised (guessed) | 0.01 |")

"""Sweeps: the same table from a process pool, a Dask cluster, any worker count, and after a SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from invcal.sweep.definitions import SWEEPS
from invcal.sweep.engine import point_key, point_seed, run_sweep
from invcal.sweep.report import SUMMARIES, pareto_mask

SEED = 3


def quiet():
    import io

    return io.StringIO()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    run = run_sweep(SWEEPS["weights"], out, SEED, workers=2, quick=True, stream=quiet())
    assert run.computed == run.total == len(SWEEPS["weights"].points(True))
    return run.csv.read_bytes()


def test_worker_count_does_not_change_results(reference, tmp_path):
    run = run_sweep(SWEEPS["weights"], tmp_path, SEED, workers=1, quick=True, stream=quiet())
    assert run.csv.read_bytes() == reference


def test_dask_cluster_gives_the_same_table(reference, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run = run_sweep(SWEEPS["weights"], tmp_path, SEED, scheduler=cluster.scheduler_address, quick=True,
                        stream=quiet())
    assert run.computed == run.total and run.csv.read_bytes() == reference


def test_rerun_skips_finished_points(reference, tmp_path):
    first = run_sweep(SWEEPS["weights"], tmp_path, SEED, workers=2, quick=True, stream=quiet())
    again = run_sweep(SWEEPS["weights"], tmp_path, SEED, workers=2, quick=True, stream=quiet())
    assert again.cached == first.total and again.computed == 0 and again.csv.read_bytes() == reference


def test_sigkill_and_resume_gives_the_same_table(tmp_path):
    args = [sys.executable, "-m", "invcal", "sweep", "workspace", "--quick", "--seed", str(SEED), "--workers",
            "1"]
    clean = tmp_path / "clean"
    assert subprocess.run(args + ["--out", str(clean)], capture_output=True).returncode == 0
    killed = tmp_path / "killed"
    points = killed / "sweep_workspace_points"
    total = len(SWEEPS["workspace"].points(True))
    proc = subprocess.Popen(args + ["--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and (not points.exists() or len(list(points.glob("*.json"))) < 1):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker processes, mid-way
    proc.wait()
    finished = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in points.glob("*.json")}
    assert 1 <= len(finished) < total, "the kill should land mid-way"
    out = subprocess.run(args + ["--out", str(killed)], capture_output=True, text=True)
    assert out.returncode == 0
    assert f"({len(finished)} cached, {total - len(finished)} computed)" in out.stdout
    for name, (mtime, data) in finished.items():  # nothing finished was computed again
        p = points / name
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == data
    assert (killed / "sweep_workspace.csv").read_bytes() == (clean / "sweep_workspace.csv").read_bytes()


def test_sigint_says_what_is_cached_and_a_rerun_resumes(tmp_path):
    args = [sys.executable, "-m", "invcal", "sweep", "workspace", "--quick", "--seed", str(SEED), "--workers",
            "2", "--out", str(tmp_path)]
    points = tmp_path / "sweep_workspace_points"
    total = len(SWEEPS["workspace"].points(True))
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and (not points.exists() or len(list(points.glob("*.json"))) < 1):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the sweep and its workers (one process group)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("invcal: interrupted; ") and "points cached" in last and "rerun to resume" in last
    assert "Traceback" not in err
    cached = len(list(points.glob("*.json")))
    assert 1 <= cached < total and f"{cached} of {total} points cached" in last
    assert not (tmp_path / "sweep_workspace.csv").exists()
    again = subprocess.run(args, capture_output=True, text=True)
    assert again.returncode == 0 and f"({cached} cached, {total - cached} computed)" in again.stdout


def test_the_cache_key_follows_the_code(tmp_path):
    """A changed source file of the computation gives other keys, so no old point is reused."""
    import shutil

    import invcal
    from invcal.sweep import engine

    fingerprint = engine.code_fingerprint.__wrapped__  # uncached: the files change under it
    root = tmp_path / "invcal"
    shutil.copytree(Path(invcal.__file__).parent, root)
    before = fingerprint(root)
    assert before == fingerprint(None)  # a copy of the package: the same code, the same keys
    (root / "cli" / "study.py").write_text("# the command line is not the computation\n")
    assert fingerprint(root) == before
    newton = root / "compensate" / "newton.py"
    newton.write_text(newton.read_text() + "\n# edit\n")
    assert fingerprint(root) != before


def test_keys_and_seeds():
    a = point_key("noise", 1, {"x": 1.0, "y": 2})
    assert a == point_key("noise", 1, {"y": 2, "x": 1.0})  # canonical JSON: key order does not matter
    assert a != point_key("noise", 2, {"x": 1.0, "y": 2}) != point_key("weights", 1, {"x": 1.0, "y": 2})
    assert point_seed(1, a).generate_state(2).tolist() == point_seed(1, a).generate_state(2).tolist()
    assert pareto_mask([[1, 2], [2, 1], [2, 2], [0.5, 3]]).tolist() == [True, True, False, True]


@pytest.mark.parametrize("name", ["weights", "workspace", "noise"])
def test_summaries(name, tmp_path):
    run = run_sweep(SWEEPS[name], tmp_path, SEED, workers=2, quick=True, stream=quiet())
    files = SUMMARIES[name](run.csv, tmp_path)
    md = next(f for f in files if f.suffix == ".md").read_text()
    assert md.startswith(f"# Sweep `{name}`") and "![" in md
    df = pd.read_csv(run.csv)
    assert len(df) > 0 and df.notna().all().all()
    record = json.loads(next((tmp_path / f"sweep_{name}_points").glob("*.json")).read_text())
    assert record["sweep"] == name and record["seed"] == SEED

"""Shared test settings.

Hypothesis runs derandomised (a fixed seed), so every CI run draws the same
examples and a failure reproduces exactly.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from invcal.errors import EXIT_INPUT

settings.register_profile(
    "invcal",
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("invcal")


def pytest_configure(config):
    """The compiled libraries of a test run go to a folder of its own (removed at the end), never into the
    user's cache: every run compiles what it uses, as a fresh machine would. A given ``INVCAL_CACHE_DIR`` is kept."""
    import os
    import tempfile

    if "INVCAL_CACHE_DIR" not in os.environ:
        config._invcal_cache = tempfile.TemporaryDirectory(prefix="invcal-test-cache-")
        os.environ["INVCAL_CACHE_DIR"] = config._invcal_cache.name


def pytest_unconfigure(config):
    cache = getattr(config, "_invcal_cache", None)
    if cache is not None:
        import os

        os.environ.pop("INVCAL_CACHE_DIR", None)
        cache.cleanup()


def random_robot(rng, n=6, offsets=True):
    """A D-H robot with arbitrary parameters: lengths up to 500 mm, any twist."""
    from invcal import DHRobot

    return DHRobot(
        a=rng.uniform(-500.0, 500.0, n),
        d=rng.uniform(-500.0, 500.0, n),
        alpha=rng.uniform(-np.pi, np.pi, n),
        theta_offset=rng.uniform(-np.pi, np.pi, n) if offsets else None,
        name="random",
    )


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def write_targets(path, T, q=None, ids=None, delimiter=","):
    """A targets CSV: ``point_id``, the poses ``T`` ``(K, 4, 4)`` (mm, unit quaternions) and, with ``q``,
    the controller's joints ``(K, n)`` (rad); floats at full precision (``repr``)."""
    from pathlib import Path

    from invcal.model.rotations import quaternion_from_matrix

    quat = quaternion_from_matrix(T[:, :3, :3])
    header = ["point_id", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    if q is not None:
        header += [f"q{j + 1}_rad" for j in range(q.shape[1])]
    lines = [delimiter.join(header)]
    for k in range(len(T)):
        values = [ids[k] if ids else f"t{k + 1}", *(repr(float(v)) for v in T[k, :3, 3]),
                  *(repr(float(v)) for v in quat[k])]
        if q is not None:
            values += [repr(float(v)) for v in q[k]]
        lines.append(delimiter.join(values))
    Path(path).write_text("\n".join(lines) + "\n")


def refused(capsys, code, *fragments):
    """Assert a one-line refusal: exit 2 with exactly one line on stderr, naming every fragment."""
    err = capsys.readouterr().err
    assert code == EXIT_INPUT, err
    assert err.count("\n") == 1 and err.startswith("invcal"), err
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, err
    return err


def mutate(text, row, column, value):
    """``text`` (a CSV) with the cell of data row ``row`` (1-based) and ``column`` set to ``value``."""
    lines = text.splitlines()
    header = lines[0].split(",")
    fields = lines[row].split(",")
    fields[header.index(column)] = value
    lines[row] = ",".join(fields)
    return "\n".join(lines) + "\n"


def area_targets(robot, count, seed):
    """``count`` desired poses of the calibration area (as ``benchmarks/run.py``) and their nominal joints."""
    from invcal.measure.area import CalibrationArea

    area = CalibrationArea()
    T = area.poses_from_offsets(area.random_offsets(np.random.default_rng(seed), 2 * count, within="grid"))
    q0, valid = area.commanded_joints(T)
    assert valid.sum() >= count
    return T[valid][:count], q0[valid][:count]


@pytest.fixture(scope="module")
def module_compile_cache(tmp_path_factory):
    """One compile cache per test module, so each engine compiles once per run (not per test)."""
    return tmp_path_factory.mktemp("casadi-cache")


@pytest.fixture
def compile_on_in_module_cache(monkeypatch, module_compile_cache):
    """The module's temporary compile cache, compilation on (whatever the caller's environment): a module
    that tests the compiled engines themselves uses it for every test (``pytestmark``)."""
    from invcal.model import compiled

    monkeypatch.setenv(compiled.CACHE, str(module_compile_cache))
    monkeypatch.delenv(compiled.SWITCH, raising=False)

"""Running a sweep: one cached result per point, on a process pool or a Dask cluster.

Each point is a JSON-able configuration. Its key is the SHA-256 of the
canonical JSON of ``{sweep, seed, config, format, code}``, ``code`` being
invcal's version and a hash of the source of every module a point runs
(:func:`code_fingerprint`), so a changed computation never reuses an old
point; its result (the point's
rows) is written atomically to ``<out>/sweep_<name>_points/<key>.json`` as
soon as it arrives. A rerun computes only the points without a file, so an
interrupted sweep (even by SIGKILL) resumes where it stopped, and the table
assembled at the end, in the sweep's own point order, is the same whatever
the interruptions, the worker count or the executor. A point's random
numbers come from ``SeedSequence([seed, key])``, never from the order in
which points run.

Executors: a local ``concurrent.futures.ProcessPoolExecutor`` (default), or,
given a scheduler address, a ``dask.distributed.Client``; both go through the
same submit / as-completed loop.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import json
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_text

FORMAT = "invcal.sweep/1"


#: The code a sweep point runs, relative to the package: every layer up to the studies' pipeline, the
#: sweep definitions and this engine (not the command line, the summaries or the other studies).
CODE = ("errors.py", "fileio.py", "provenance.py", "model", "measure", "identify", "compensate", "evaluate",
        "study/pipeline.py", "sweep/definitions.py", "sweep/engine.py")


@functools.lru_cache(maxsize=4)
def code_fingerprint(root=None) -> str:
    """invcal's version and the SHA-256 of the source files in :data:`CODE` (names and bytes).

    ``root``: the package folder to hash (default: this installed package's).
    """
    from ..provenance import package_version

    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
    digest = hashlib.sha256()
    for entry in CODE:
        path = root / entry
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for f in files:
            digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return f"{package_version()}:{digest.hexdigest()[:16]}"


def point_key(sweep: str, seed: int, config: dict) -> str:
    """Hash of a point's full configuration and of the code that computes it (hex, 24 characters)."""
    text = json.dumps({"sweep": sweep, "seed": seed, "config": config, "format": FORMAT,
                       "code": code_fingerprint()}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def point_seed(seed: int, key: str) -> np.random.SeedSequence:
    """The point's own seed sequence, from the sweep's seed and the point's key."""
    return np.random.SeedSequence([seed, int(key[:15], 16)])


def _ignore_sigint():
    """Workers leave Ctrl-C to the sweep, which stops them and says what is cached (no worker tracebacks)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def execute_point(sweep: str, seed: int, key: str, config: dict) -> dict:
    """Compute one point (runs in a worker process or on a Dask worker)."""
    from .definitions import SWEEPS

    t0 = time.perf_counter()
    rows = SWEEPS[sweep].run_point(config, seed, point_seed(seed, key))
    columns = list(rows[0])
    return {"format": FORMAT, "sweep": sweep, "seed": seed, "key": key, "config": config, "columns": columns,
            "rows": [[row[c] for c in columns] for row in rows], "seconds": time.perf_counter() - t0}


@dataclass
class SweepRun:
    """What a run did."""

    csv: Path
    total: int
    cached: int
    computed: int
    keys: list = field(default_factory=list)


def _progress(stream, done, total, cached, t0):
    width = 30
    filled = int(width * done / max(total, 1))
    print(f"\r[{'#' * filled}{'-' * (width - filled)}] {done}/{total} points done, {total - done} left "
          f"({cached} cached), {time.perf_counter() - t0:.0f} s", end="", file=stream, flush=True)


def run_sweep(sweep, out, seed=1996, workers=None, scheduler=None, quick=False, stream=sys.stderr) -> SweepRun:
    """Run (or resume) a sweep; write ``sweep_<name>.csv``, its plots and summary.

    Parameters
    ----------
    sweep : definitions.Sweep
    out : path-like
    seed : int
    workers : int, optional
        Local process-pool size (default: the machine's CPU count).
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler; the points run there.
    quick : bool
        The sweep's reduced point list (tests).
    """
    out = Path(out)
    points_dir = out / f"sweep_{sweep.name}_points"
    points_dir.mkdir(parents=True, exist_ok=True)
    configs = sweep.points(quick)
    keys = [point_key(sweep.name, seed, c) for c in configs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"sweep {sweep.name} has duplicate points")
    todo = [(k, c) for k, c in zip(keys, configs) if not (points_dir / f"{k}.json").exists()]
    cached = len(keys) - len(todo)
    t0 = time.perf_counter()
    done = cached
    _progress(stream, done, len(keys), cached, t0)
    if todo:
        client = executor = None
        if scheduler is not None:
            from distributed import Client, as_completed

            client = Client(scheduler)
            futures = [client.submit(execute_point, sweep.name, seed, k, c, key=f"invcal-{k}", pure=False)
                       for k, c in todo]
            completed = as_completed(futures)
        else:
            executor = concurrent.futures.ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
            futures = [executor.submit(execute_point, sweep.name, seed, k, c) for k, c in todo]
            completed = concurrent.futures.as_completed(futures)
        try:
            for future in completed:
                result = future.result()
                atomic_write_text(points_dir / f"{result['key']}.json", json.dumps(result, sort_keys=True) + "\n")
                done += 1
                _progress(stream, done, len(keys), cached, t0)
        except KeyboardInterrupt:
            print(file=stream)
            raise KeyboardInterrupt(f"{done} of {len(keys)} points cached in {points_dir}; rerun to resume") from None
        finally:
            if executor is not None:
                executor.shutdown(cancel_futures=True)
            if client is not None:
                client.close()
    print(file=stream)
    rows = []
    for k in keys:
        result = json.loads((points_dir / f"{k}.json").read_text())
        rows += [dict(zip(result["columns"], values)) for values in result["rows"]]
    from ..fileio import rows_to_csv

    csv = out / f"sweep_{sweep.name}.csv"
    atomic_write_text(csv, rows_to_csv(rows))
    return SweepRun(csv, len(keys), cached, len(todo), keys)

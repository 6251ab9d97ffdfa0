"""Shared plumbing of the study scripts: arguments, tables, records."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_text, rows_to_csv
from ..provenance import run_record, write_json

DEFAULT_SEED = 1996


def write_rows(path, rows) -> Path:
    """Write dict rows as CSV (full-precision floats), atomically; returns the path."""
    atomic_write_text(path, rows_to_csv(rows))
    return Path(path)


def write_record(out, name, seed, config, **extra) -> Path:
    """Write ``<out>/<name>.json``: kind, seed, config, package versions."""
    path = Path(out) / f"{name}.json"
    write_json(path, run_record(f"study {name}", seed, config, **extra))
    return path


def summary_rows(method, values_mm, values_deg=None, **labels):
    """Long-format ``method, metric, mean, sd, max`` rows for position (mm) and orientation (deg).

    ``labels`` come first in each row; ``values_deg=None`` gives the position row only.
    """
    rows = []
    metrics = [("position_mm", values_mm)] + ([] if values_deg is None else [("orientation_deg", values_deg)])
    for metric, v in metrics:
        v = np.asarray(v, dtype=float)
        row = dict(labels)
        row.update(method=method, metric=metric, mean=float(v.mean()),
                   sd=float(v.std(ddof=1)) if v.size > 1 else 0.0, max=float(v.max()))
        rows.append(row)
    return rows


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})")
    p.add_argument("--quick", action="store_true", help="reduced size, for tests")
    return p


def run_main(module, description, argv=None):
    """Command-line entry of a study module: compute, then plot if it has a figure."""
    args = parser(description).parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = module.compute(out, seed=args.seed, quick=args.quick)
    if hasattr(module, "plot"):
        written = list(written) + list(module.plot(out))
    for path in written:
        print(f"wrote {path}")


def _ignore_sigint():
    """Worker initializer: Ctrl-C is the parent's to handle (it terminates the workers)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def parallel_map(function, args, workers) -> list:
    """``[function(*a) for a in args]``, in ``workers`` processes when more than one (results in order).

    Each call must be independent and seeded by its arguments, so the results do not depend on
    ``workers``. The workers ignore Ctrl-C; on Ctrl-C or an error in a call the parent terminates them
    at once (no queued call runs on) and raises.
    """
    args = list(args)
    if workers <= 1 or len(args) <= 1:
        return [function(*a) for a in args]
    import multiprocessing

    # not "fork": a process forked while another thread (a Dask or BLAS pool, a solver's) holds a lock can
    # deadlock in the child; the forkserver forks workers from a fresh single-threaded server
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    pool = multiprocessing.get_context(method).Pool(min(workers, len(args)), initializer=_ignore_sigint)
    try:
        pending = pool.starmap_async(function, args, chunksize=1)
        while True:
            try:
                out = pending.get(timeout=0.2)  # wake up so that Ctrl-C reaches this process at once
                break
            except multiprocessing.TimeoutError:
                continue
        pool.close()
        pool.join()
        return out
    except BaseException:
        pool.terminate()
        pool.join()
        raise

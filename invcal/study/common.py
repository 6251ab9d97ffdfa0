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

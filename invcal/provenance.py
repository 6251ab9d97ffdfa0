"""What every output records: its config, its seed and the package versions."""

from __future__ import annotations

import json
import platform
from importlib import metadata

from .fileio import atomic_write_text

_PACKAGES = ("invcal", "numpy", "scipy", "casadi", "pin", "cvxpy", "pandas", "matplotlib", "scikit-learn",
             "threadpoolctl")


def versions() -> dict:
    """Python and package versions (``None`` for a package that is not installed)."""
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def write_json(path, data: dict) -> None:
    """Write ``data`` as sorted, indented JSON, atomically (stable bytes for equal data)."""
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n")


def run_record(kind: str, seed, config: dict, **extra) -> dict:
    """The JSON record of one run: what, with which seed and settings, on which versions."""
    record = {"kind": kind, "seed": seed, "config": config, "versions": versions()}
    record.update(extra)
    return record


def package_version() -> str:
    """invcal's installed version (``invcal --version``, sweep cache keys)."""
    try:
        return metadata.version("invcal")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
        return "unknown"

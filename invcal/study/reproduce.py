"""``invcal reproduce``: every study of the paper, then ``REPORT.md``."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ..provenance import run_record, write_json
from . import (
    cost,
    explain,
    fig4,
    fig5,
    fig6,
    fig7_9,
    generalisation,
    planning,
    table2,
    table3,
    table3_seeds,
    table4,
)
from .report import write_report
from .tuning import read_tuned

STUDIES = (("table2", table2), ("table3", table3), ("table3_seeds", table3_seeds), ("table4", table4),
           ("explain", explain), ("fig4", fig4), ("fig5", fig5), ("fig6", fig6), ("fig7_9", fig7_9), ("cost", cost),
           ("generalisation", generalisation), ("planning", planning))


def reproduce(out="results", seed=1996, quick=False, stream=None, tuning=None) -> list:
    """Run every study into ``out``, with a progress line per study; returns the files written.

    ``tuning``: the ``tuning.csv`` whose chosen hyper-parameters the studies use (default
    ``<out>/tuning.csv``, written by ``studies/tuning.py``); it is read first, so a missing or bad
    file stops the run before any work, and copied beside the results.

    The files are built in a temporary sibling folder and moved into ``out``
    only when every study has finished, so an interrupted or failed run
    leaves ``out`` as it was (other files already in ``out``, such as the
    sweeps' or the benchmarks', are kept).
    """
    stream = sys.stderr if stream is None else stream
    out = Path(out)
    tuning = out / "tuning.csv" if tuning is None else Path(tuning)
    read_tuned(tuning)  # refuse a missing or bad file before any work
    out.parent.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        try:
            shutil.copyfile(tuning, build / "tuning.csv")
            written = _run_all(build, seed, quick, stream, out)
        except BaseException:
            print(file=stream, flush=True)  # end the progress line before the error or interruption
            raise
        out.mkdir(exist_ok=True)
        moved = []
        for path in written:
            rel = Path(path).relative_to(build)
            target = out / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)
            moved.append(target)
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return moved


def _run_all(build, seed, quick, stream, out):
    written, seconds = [build / "tuning.csv"], {}  # the hyper-parameters read, copied beside the results
    total = len(STUDIES) + 1
    for k, (name, module) in enumerate(STUDIES, start=1):
        print(f"[{k}/{total}] {name} ...", file=stream, end="", flush=True)
        t0 = time.perf_counter()
        files = list(module.compute(build, seed=seed, quick=quick))
        if hasattr(module, "plot"):
            files += list(module.plot(build))
        seconds[name] = time.perf_counter() - t0
        written += files
        print(f" {seconds[name]:.1f} s, {len(files)} files", file=stream, flush=True)
    print(f"[{total}/{total}] REPORT.md ...", file=stream, end="", flush=True)
    written.append(write_report(build, seed, seconds, quick))
    record = build / "reproduce.json"
    write_json(record, run_record("invcal reproduce", seed, {"quick": quick},
                                  files=sorted(str(Path(p).relative_to(build)) for p in written)))
    written.append(record)
    print(f" done; {len(written)} files in {out}/ in {sum(seconds.values()):.0f} s", file=stream, flush=True)
    return [Path(p) for p in written]

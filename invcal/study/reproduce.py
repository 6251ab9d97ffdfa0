"""``invcal reproduce``: every study of the paper, then ``REPORT.md``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..provenance import run_record, write_json
from . import cost, fig4, fig5, fig6, fig7_9, table2, table3, table4
from .report import write_report

STUDIES = (("table2", table2), ("table3", table3), ("table4", table4), ("fig4", fig4), ("fig5", fig5),
           ("fig6", fig6), ("fig7_9", fig7_9), ("cost", cost))


def reproduce(out="results", seed=1996, quick=False, stream=sys.stderr) -> list:
    """Run every study into ``out``, with a progress line per study; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written, seconds = [], {}
    total = len(STUDIES) + 1
    for k, (name, module) in enumerate(STUDIES, start=1):
        print(f"[{k}/{total}] {name} ...", file=stream, end="", flush=True)
        t0 = time.perf_counter()
        files = list(module.compute(out, seed=seed, quick=quick))
        if hasattr(module, "plot"):
            files += list(module.plot(out))
        seconds[name] = time.perf_counter() - t0
        written += files
        print(f" {seconds[name]:.1f} s, {len(files)} files", file=stream, flush=True)
    print(f"[{total}/{total}] REPORT.md ...", file=stream, end="", flush=True)
    written.append(write_report(out, seed, seconds, quick))
    record = out / "reproduce.json"
    write_json(record, run_record("invcal reproduce", seed, {"quick": quick},
                                  files=sorted(str(Path(p).relative_to(out)) for p in written)))
    written.append(record)
    print(f" done; {len(written)} files in {out}/ in {sum(seconds.values()):.0f} s", file=stream, flush=True)
    return written

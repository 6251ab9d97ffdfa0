"""Cost: the paper's operation counts beside our measured time per compensation.

The paper counts, per pose, about 600 addition-equivalent operations for
the six pi-sigma networks (1 trigonometric call, 48 multiplications and 42
additions each, ~100 additions) and 720 for one Newton-Raphson iteration
(12 trigonometric calls, 356 multiplications, 268 additions), 1440 for the
two it needs. Here every method's compensation of the 100 test poses is
timed in one batch (time per pose), one pose at a time through the batched
API (``single_pose``) and one pose at a time through
:class:`invcal.compensate.realtime.RealtimeCompensator` (``realtime``, the latency a
controller sees), medians of repeated runs in this process, against the
25 ms control cycle. Writes
``cost.csv`` (wall times: they differ run to run and machine to machine) and
``cost.json``.
"""

from __future__ import annotations

import platform

import numpy as np

from ..compensate.optimisation import IpoptOptimisation
from ..compensate.realtime import RealtimeCompensator
from ..measure.paths import CYCLE_S
from ..timing import median_seconds
from . import pipeline
from .common import write_record, write_rows
from .tuning import run_tuned

PAPER_OPERATIONS = {"pisigma": 600, "pisigma_lms": 600, "newton_raphson": 1440}


def compute(out, seed, quick=False):
    cal = run_tuned(out, seed, quick)
    test = cal.data.subsets.test
    singles = test[: 5 if quick else 20]
    repeats = 3 if quick else 7
    rows = []
    for method in pipeline.METHODS:
        if method == "before":
            continue
        # the optimisation is timed on its fast engine (batched LM); IPOPT's row is below
        comp = cal.fast_optimisation if method == "optimisation" else cal.compensators[method]
        measured = method in pipeline.MEASUREMENT_METHODS

        def batched(index, comp=comp, measured=measured):
            T, q0 = cal.data.desired[index], cal.data.q_nominal[index]
            return comp.compensate(T, q0, cal.data.measurements.T[index]) if measured else comp.compensate(T, q0)

        batch = median_seconds(lambda f=batched: f(test), repeats) / test.size
        single = median_seconds(lambda f=batched: [f(np.array([i])) for i in singles], repeats) / singles.size
        try:
            fast = RealtimeCompensator(comp)
        except TypeError:  # no real-time form (the scikit-learn and compliance baselines)
            fast = None
        args = [(cal.data.desired[i], cal.data.q_nominal[i], cal.data.measurements.T[i]) for i in singles]
        realtime = (median_seconds(lambda f=fast: [f(*a) for a in args], repeats) / singles.size
                    if fast is not None else float("nan"))
        for mode, seconds in (("batch", batch), ("single_pose", single), ("realtime", realtime)):
            rows.append({"method": method, "mode": mode, "us_per_point": 1e6 * seconds,
                         "cycle_fraction": seconds / CYCLE_S,
                         "paper_operations": PAPER_OPERATIONS.get(method, "")})
    ipopt = IpoptOptimisation(cal.ident_ours.robot)
    T, q0, M = (cal.data.desired[singles], cal.data.q_nominal[singles], cal.data.measurements.T[singles])
    seconds = median_seconds(lambda: ipopt.compensate(T, q0, M), max(1, repeats // 2)) / singles.size
    rows.append({"method": "optimisation_ipopt", "mode": "single_pose", "us_per_point": 1e6 * seconds,
                 "cycle_fraction": seconds / CYCLE_S, "paper_operations": ""})
    return [write_rows(out / "cost.csv", rows),
            write_record(out, "cost", seed, {"quick": quick, "batch_points": int(test.size),
                                             "single_poses": int(singles.size), "repeats": repeats,
                                             "machine": platform.machine(), "processor": platform.processor(),
                                             "paper_operations": PAPER_OPERATIONS},
                         nondeterministic_files=["cost.csv"])]

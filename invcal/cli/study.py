"""``invcal reproduce`` and ``invcal sweep``: the studies."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import UsageError, check_output_dir, whole_number


def _cmd_reproduce(args) -> int:
    from ..study.pipeline import TUNING_SEEDS
    from ..study.reproduce import reproduce
    from ..study.tuning import TuningFileError, read_tuned

    check_output_dir(args.out)
    if args.seed in TUNING_SEEDS:
        raise UsageError(f"--seed {args.seed} is a tuning seed (hyper-parameters are chosen on "
                         f"{', '.join(map(str, TUNING_SEEDS))}); report on another seed")
    tuning = Path(args.out) / "tuning.csv" if args.tuning is None else Path(args.tuning)
    try:
        read_tuned(tuning)
    except (FileNotFoundError, TuningFileError) as exc:
        raise UsageError(str(exc)) from None
    reproduce(args.out, args.seed, args.quick, tuning=tuning)
    return 0


def _cmd_sweep(args) -> int:
    from ..sweep.definitions import SWEEPS
    from ..sweep.engine import run_sweep
    from ..sweep.report import SUMMARIES

    check_output_dir(args.out)
    run = run_sweep(SWEEPS[args.name], args.out, args.seed, workers=args.workers, scheduler=args.scheduler,
                    quick=args.quick)
    files = SUMMARIES[args.name](run.csv, Path(args.out))
    print(f"{run.total} points ({run.cached} cached, {run.computed} computed); wrote {run.csv}, "
          + ", ".join(str(f) for f in files))
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    rep = sub.add_parser(
        "reproduce",
        help="regenerate every table and figure of the paper and REPORT.md",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run every study (Tables 2-4, Figs. 4-9, cost) on the built-in Puma 560 and the default "
        "simulation, writing CSV tables, PNG figures, a JSON record per study and REPORT.md.",
        epilog="examples:\n  invcal reproduce\n  invcal reproduce --out /tmp/results --seed 7",
    )
    rep.add_argument("--out", default="results", metavar="DIR", help="output directory (default results/)")
    rep.add_argument("--seed", type=whole_number(0), default=1996, help="random seed (default 1996)")
    rep.add_argument("--quick", action="store_true", help="reduced sizes (for tests; not the numbers to quote)")
    rep.add_argument("--tuning", metavar="FILE", default=None,
                     help="the hyper-parameters chosen by studies/tuning.py (default DIR/tuning.csv)")
    rep.set_defaults(func=_cmd_reproduce)

    sweep = sub.add_parser(
        "sweep",
        help="parameter sweeps: weights (Q, Λ), workspace size, noise",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run a parameter sweep, each point cached under the hash of its configuration in "
        "OUT/sweep_NAME_points/ (an interrupted sweep resumes), on a local process pool or a Dask cluster. "
        "Writes OUT/sweep_NAME.csv, OUT/sweep_NAME.png and OUT/sweep_NAME.md.",
        epilog="examples:\n  invcal sweep weights\n  invcal sweep workspace --workers 2 --out sweeps/\n"
        "  invcal sweep noise --scheduler tcp://127.0.0.1:8786",
    )
    sweep.add_argument("name", choices=("weights", "workspace", "noise"), metavar="NAME",
                       help="weights: Q (balance L) and Λ of the Hopfield network; workspace: the area's size and "
                            "the training poses; noise: measurement noise and the non-geometric errors")
    sweep.add_argument("--out", default="results", metavar="DIR", help="output directory (default results/)")
    sweep.add_argument("--workers", type=whole_number(1), default=None, help="local process-pool size (default: CPU count)")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="a dask.distributed scheduler address; the points run on its workers")
    sweep.add_argument("--seed", type=whole_number(0), default=1996, help="random seed (default 1996)")
    sweep.add_argument("--quick", action="store_true", help="a reduced point list (tests)")
    sweep.set_defaults(func=_cmd_sweep)

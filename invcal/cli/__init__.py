"""The ``invcal`` command line, one module per command group, listed in workflow order.

Every command reports bad input as one line naming the file (and the key,
row or column) on standard error and exits with status 2, writing nothing.

Layer: the top one; it may import every package of invcal.
"""

from __future__ import annotations

import argparse
import os
import sys

from . import compensate, evaluate, identify, robot, simulate, study
from .common import UsageError

#: The commands in the order of the work: model, measure, identify, compensate, evaluate, export; studies.
REGISTER = (robot.register, simulate.register, identify.register, compensate.register, evaluate.register,
            robot.register_export, study.register)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="invcal",
        description="Inverse robot calibration (Zhong, Lewis & N-Nagy 1996) and beyond.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  invcal reproduce",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in REGISTER:
        register(sub)
    return parser


def main(argv=None) -> int:
    from ..compensate.workflow import WorkflowError
    from ..measure.measurements import MeasurementFileError
    from ..model.robotfile import RobotFileError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, RobotFileError, MeasurementFileError, WorkflowError) as exc:
        print(f"invcal: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: not an error
        sys.stdout = open(os.devnull, "w")
        return 0


__all__ = ["UsageError", "build_parser", "main"]

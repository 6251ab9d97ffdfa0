"""The ``invcal`` command line, one module per command group, listed in workflow order.

Every command reports bad input as one line naming the file (and the key,
row or column) on standard error and exits with status 2, writing nothing.

Layer: the top one; it may import every package of invcal.
"""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_STATUSES, InputError
from ..provenance import package_version
from . import compensate, evaluate, identify, plan, robot, simulate, study, validate
from .common import UsageError

#: The commands in the order of the work: model, measure, identify, compensate, evaluate, export; studies.
REGISTER = (robot.register, plan.register, simulate.register, identify.register, validate.register,
            compensate.register, evaluate.register, robot.register_export, study.register)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``invcal COMMAND: error: ... (invcal COMMAND --help)``, exit 2."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="invcal",
        description="Inverse robot calibration (Zhong, Lewis & N-Nagy 1996) and beyond.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands in the order of the work: robot, plan, simulate, identify, validate, fit, compensate, evaluate, "
        "export-urdf; studies: reproduce, sweep.\n\nexit statuses:\n"
        + "\n".join(f"  {code:<4} {text}" for code, text in EXIT_STATUSES.items())
        + "\n\nexample:\n  invcal reproduce",
    )
    parser.add_argument("--version", action="version", version=f"invcal {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for register in REGISTER:
        register(sub)
    return parser


def main(argv=None) -> int:
    """Run one command; returns its exit status (see :mod:`invcal.errors`)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed in one line
        return int(exc.code or 0)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"invcal: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        print(f"invcal: interrupted; {str(exc) or 'nothing written'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into e.g. `head`: not an error
        sys.stdout = open(os.devnull, "w")
        return EXIT_OK
    except OSError as exc:  # the file system refused (a read or write the checks could not foresee)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"invcal: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT


def _one_line(exc) -> str:
    return " ".join(str(exc).split("\n"))


__all__ = ["UsageError", "build_parser", "main"]

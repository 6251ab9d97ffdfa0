"""``invcal robot show|export`` and ``invcal export-urdf``: robot models in and out."""

from __future__ import annotations

import argparse

import numpy as np

from .common import UsageError, check_output_file


def _format_robot(robot) -> str:
    header = ("joint", "a_mm", "d_mm", "alpha_deg", "theta_offset_deg", "lower_deg", "upper_deg")
    rows = []
    for i in range(robot.n):
        rows.append(
            (
                f"{i + 1}",
                f"{robot.a[i]:.4f}",
                f"{robot.d[i]:.4f}",
                f"{np.degrees(robot.alpha[i]):.4f}",
                f"{np.degrees(robot.theta_offset[i]):.4f}",
                f"{np.degrees(robot.lower[i]):.1f}" if np.isfinite(robot.lower[i]) else "-",
                f"{np.degrees(robot.upper[i]):.1f}" if np.isfinite(robot.upper[i]) else "-",
            )
        )
    formula = "A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)"
    if robot.hayati.any():
        header = header + ("beta_deg",)
        rows = [r + (f"{np.degrees(robot.beta[i]):.4f}" if robot.hayati[i] else "-",) for i, r in enumerate(rows)]
        formula += " [Ry(beta_i) on Hayati links]"
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(header)]
    lines = [
        f"{robot.name or '(unnamed)'}: {robot.n} revolute joints, standard Denavit-Hartenberg",
        f"  {formula}, base to flange",
        "",
        "  ".join(h.rjust(w) for h, w in zip(header, widths)),
    ]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


def _cmd_robot_show(args) -> int:
    from ..model.builtin import resolve_robot

    print(_format_robot(resolve_robot(args.robot)))
    return 0


def _cmd_robot_export(args) -> int:
    from ..model.builtin import BUILTIN_ROBOTS

    check_output_file(args.out, "OUT.toml")
    if args.name not in BUILTIN_ROBOTS:
        raise UsageError(f"unknown built-in robot {args.name!r} (built-in: {', '.join(sorted(BUILTIN_ROBOTS))})")
    BUILTIN_ROBOTS[args.name]().save(args.out)
    print(f"wrote {args.out}")
    return 0


def _cmd_export_urdf(args) -> int:
    from ..model.builtin import resolve_robot
    from ..model.urdf import export_urdf

    check_output_file(args.out, "OUT.urdf")
    robot = resolve_robot(args.identified)
    export_urdf(robot, args.out)
    print(f"wrote {args.out} ({robot.n} revolute joints, metres)")
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    robot = sub.add_parser("robot", help="show or export robot models")
    robot_sub = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION")
    show = robot_sub.add_parser(
        "show",
        help="print the D-H table of a built-in robot or a robot file",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  invcal robot show puma560\n  invcal robot show my_robot.toml",
    )
    show.add_argument("robot", metavar="NAME_OR_FILE", help="built-in robot name or robot file (TOML)")
    show.set_defaults(func=_cmd_robot_show)
    export = robot_sub.add_parser(
        "export",
        help="write a built-in robot as a robot file",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  invcal robot export puma560 puma560.toml",
    )
    export.add_argument("name", metavar="NAME", help="built-in robot name")
    export.add_argument("out", metavar="OUT.toml", help="robot file to write")
    export.set_defaults(func=_cmd_robot_export)


def register_export(sub) -> None:
    """Add ``invcal export-urdf`` (listed after evaluate: the calibrated robot goes out last)."""
    urdf = sub.add_parser(
        "export-urdf",
        help="write a (calibrated) robot file as URDF, in metres",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  invcal export-urdf id/identified.toml puma560_calibrated.urdf",
    )
    urdf.add_argument("identified", metavar="ROBOT", help="a robot file (e.g. identify's OUT/identified.toml) or a "
                      "built-in name (puma560)")
    urdf.add_argument("out", metavar="OUT.urdf", help="the URDF file to write (must not exist)")
    urdf.set_defaults(func=_cmd_export_urdf)

"""``invcal robot show|export`` and ``invcal export-urdf``: robot models in and out."""

from __future__ import annotations

import argparse

import numpy as np

from .common import UsageError, add_link_options, check_output_file, robot_from_args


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


def _table(header, rows):
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(header)]
    return ["  ".join(h.rjust(w) for h, w in zip(header, widths))] + \
        ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]


def _placement_cells(T):
    from ..model.urdf import rpy_from_matrix

    # + 0.0: no "-0.0000"
    return [f"{v + 0.0:.4f}" for v in T[:3, 3]] + [f"{np.degrees(v) + 0.0:.4f}" for v in rpy_from_matrix(T[:3, :3])]


def _limit(value, prismatic):
    if not np.isfinite(value):
        return "-"
    return f"{value:.3f} mm" if prismatic else f"{np.degrees(value):.2f} deg"


def _format_chain(chain) -> str:
    """The joints of a serial chain: names, types, axes, placements (xyz mm, rpy deg), offsets and limits."""
    kinds = {"revolute": 0, "prismatic": 0}
    for t in chain.joint_types:
        kinds[t] += 1
    count = ", ".join(f"{v} {k}" for k, v in kinds.items() if v)
    header = ("joint", "name", "type", "axis", "x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg",
              "offset", "lower", "upper")
    rows = []
    for i in range(chain.n):
        prismatic = bool(chain.prismatic[i])
        unit = "mm" if prismatic else "deg"
        offset = (chain.offsets[i] if prismatic else np.degrees(chain.offsets[i])) + 0.0
        rows.append((str(i + 1), chain.joint_names[i], chain.joint_types[i],
                     "[" + " ".join(f"{v:.4g}" for v in chain.axes[i]) + "]", *_placement_cells(chain.placements[i]),
                     f"{offset:.4f} {unit}", f"{_limit(chain.lower[i], prismatic)}",
                     f"{_limit(chain.upper[i], prismatic)}"))
    rows.append(("flange", chain.flange_name, "fixed", "-", *_placement_cells(chain.placements[chain.n]), "-", "-",
                 "-"))
    lines = [f"{chain.name or '(unnamed)'}: serial chain of {chain.n} joints ({count}), placement form",
             ("  T(q) = B M_0 J_0(q_0 + o_0) ... M_{n-1} J_{n-1}(q_{n-1} + o_{n-1}) M_n X; placements in the previous "
              "joint's frame (xyz mm, URDF rpy deg); axes in the joint frame; offsets and limits in deg (revolute) "
              "or mm (prismatic)"),
             f"  flange (tip link): {chain.flange_name}", ""]
    lines += _table(header, rows)
    for key, T in (("base", chain.base), ("tool", chain.tool)):
        if not np.array_equal(T, np.eye(4)):
            cells = _placement_cells(T)
            lines.append(f"{key}: xyz_mm [{', '.join(cells[:3])}], rpy_deg [{', '.join(cells[3:])}]"
                         + (" (a tool point: positions only)" if key == "tool" and chain.tool_point else ""))
    for name, point in zip(chain.marker_names, chain.marker_points):
        lines.append(f"marker {name}: [{', '.join(f'{v:.4f}' for v in point)}] mm in tool coordinates")
    return "\n".join(lines)


def _cmd_robot_show(args) -> int:
    from ..model.chain import SerialChain

    robot = robot_from_args(args.robot, args)
    print(_format_chain(robot) if isinstance(robot, SerialChain) else _format_robot(robot))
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
    from ..model.urdf import export_urdf

    check_output_file(args.out, "OUT.urdf")
    robot = robot_from_args(args.identified, args)
    export_urdf(robot, args.out)
    prismatic = int(np.sum(getattr(robot, "prismatic", np.zeros(robot.n, bool))))
    kinds = f"{robot.n - prismatic} revolute" + (f" and {prismatic} prismatic" if prismatic else "")
    print(f"wrote {args.out} ({kinds} joints, metres)")
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``invcal`` subparsers."""
    robot = sub.add_parser("robot", help="show or export robot models")
    robot_sub = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION")
    show = robot_sub.add_parser(
        "show",
        help="print the D-H table or the joint placements of a built-in robot, a robot file or a URDF",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="A D-H robot prints its D-H table; a serial chain (a placement-form robot file, a URDF, a D-H "
        "file with a prismatic joint) its joints: names, types, axes, placements (xyz mm, rpy deg), offsets and "
        "limits (deg for revolute, mm for prismatic joints), the flange (tip link), base, tool and markers.",
        epilog="examples:\n  invcal robot show puma560\n  invcal robot show my_robot.toml\n"
        "  invcal robot show arm.urdf --base-link base_link --tip-link tool0",
    )
    show.add_argument("robot", metavar="NAME_OR_FILE", help="built-in robot name, robot file (TOML) or URDF")
    add_link_options(show)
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
    urdf.add_argument("identified", metavar="ROBOT", help="a robot file (e.g. identify's OUT/identified.toml; D-H or "
                      "placement form), a URDF or a built-in name (puma560)")
    urdf.add_argument("out", metavar="OUT.urdf", help="the URDF file to write (must not exist)")
    add_link_options(urdf)
    urdf.set_defaults(func=_cmd_export_urdf)

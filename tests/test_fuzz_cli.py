"""Fuzz test of every command (issue 13, section D): malformed inputs through ``main(argv)``, in-process.

Valid files are made once per session with the real commands (``simulate``,
``identify``, ``robot export``, ``fit``, ``compensate``); each Hypothesis
example then breaks ONE thing, an input file (a CSV, a robot file, a
compensator file) or one option or the output path, runs one command in a
fresh directory (its working directory) and checks, for every example:

* the exit status is 0 or a documented one (2; 1 only for identify, 3 only for compensate);
* stderr has no traceback, no exception class names at a line start, no Python warnings;
* a refusal (2) is one line: the last stderr line starts with "invcal" and says "error",
  every earlier line is a progress line (ends with "..."), and the line names the broken file;
* a failure writes nothing: no new file or directory, no existing file changed
  (identify's 1 may leave ``report.md``; compensate's 3 writes its file with per-row statuses);
* what must be refused (the README's list: missing/duplicate columns, non-numbers, NaN/inf, wrong
  units, duplicate rows, joints outside the limits, unknown/missing/ill-typed robot-file keys, ...)
  exits 2; what is the same data in another spelling (a BOM, CRLF, quoted or padded fields, shuffled
  rows or columns, a negated quaternion, q in degrees under ``_deg``) exits 0;
* exit 0 comes with a sound result: non-empty CSVs readable by invcal's own readers, no NaN where a
  row says ok/converged, finite numbers in every file written.

A failure does not stop a test: every example runs, the distinct faults (deduplicated by command,
check and cause) are collected, and the test fails at its end listing each with a reproducing command
line, what was changed in the file and what happened; the same list is written to
``fuzz_failures.md`` in the session's temporary directory (its path is in the message).

One test per command (robot show, robot export, export-urdf, simulate, identify, fit, compensate,
evaluate; reproduce and sweep only with outputs they must refuse before any work), about 950 examples,
derandomised, 30-45 s on two cores; ``INVCAL_FUZZ_SCALE=3`` runs three times as many. Not fuzzed
through identify, for time: rows no model fits (radians under ``_deg``, a shuffled column, a 1.5 m
outlier in position-only data), on which IPOPT runs its 3000 iterations, 40-70 s for 40 rows.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import shlex
import sys
import tempfile
import time
import traceback
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from invcal.cli import main

Q = [f"q{j}_rad" for j in range(1, 7)]
P = ["x_mm", "y_mm", "z_mm"]
R = ["qw", "qx", "qy", "qz"]
SUCCESS = ("ok", "converged")
TARGET_ROWS = 10
EPOCHS = "30"  # fit: a few LM iterations (the happy path is affordable; its numbers are not the point)
SLOW_SECONDS = 20.0  # one example on 10-40 rows; slower is a fault (a hang on malformed input)


#: INVCAL_FUZZ_SCALE=k multiplies every test's examples (a deeper, slower run; the default 1 is what CI runs)
SCALE = max(1, int(os.environ.get("INVCAL_FUZZ_SCALE", "1")))


def fuzz_settings(n):
    return settings(max_examples=n * SCALE, derandomize=True, database=None, deadline=None, print_blob=False,
                    suppress_health_check=list(HealthCheck))


# ------------------------------------------------------------------------------------------------ running


@dataclass
class Run:
    status: int
    stdout: str
    stderr: str
    seconds: float


def _show_warning(message, category, filename, lineno, file=None, line=None):
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def run_cli(argv) -> Run:
    """``main(argv)`` as the ``invcal`` script runs it: an escaping exception is a traceback and status 1,
    warnings are printed to stderr with Python's default filters (once per place, no deprecations)."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with warnings.catch_warnings(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category)
        warnings.showwarning = _show_warning
        try:
            status = main(list(argv))
        except SystemExit as exc:
            code = exc.code
            if code is None:
                status = 0
            elif isinstance(code, int):
                status = code
            else:
                print(code, file=sys.stderr)
                status = 1
        except Exception:  # noqa: BLE001 -- what the console script would print
            traceback.print_exc(file=sys.stderr)
            status = 1
    return Run(status, out.getvalue(), err.getvalue(), time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------ inputs


def _csv_rows(text):
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], [r for r in rows[1:] if r]


def _csv_text(header, rows, delimiter=",", terminator="\n", quoting=csv.QUOTE_MINIMAL):
    out = io.StringIO()
    w = csv.writer(out, delimiter=delimiter, lineterminator=terminator, quoting=quoting)
    w.writerow(header)
    w.writerows(rows)
    return out.getvalue()


@pytest.fixture(scope="session")
def inputs(tmp_path_factory):
    """Valid inputs made with the real commands: measurements, robot files, targets, compensators, joints."""
    d = tmp_path_factory.mktemp("fuzz_inputs")
    steps = [
        ["simulate", "--out", str(d / "m.csv"), "--points", "random:40", "--seed", "1"],
        ["simulate", "--out", str(d / "tracker.csv"), "--points", "random:40", "--seed", "2", "--instrument",
         "tracker"],
        ["robot", "export", "puma560", str(d / "r.toml")],
        ["identify", "puma560", str(d / "m.csv"), "--out", str(d / "id")],
    ]
    for argv in steps:
        run = run_cli(argv)
        assert run.status == 0, (argv, run.stderr)
    header, rows = _csv_rows((d / "m.csv").read_text())
    keep = [header.index(c) for c in ["point_id"] + P + R]
    (d / "targets.csv").write_text(_csv_text([header[k] for k in keep],
                                             [[r[k] for k in keep] for r in rows[:TARGET_ROWS]]))
    # targets with the controller's joints: the desired pose is the nominal model's at those joints (what a
    # controller commands), not the pose measured there, which the nominal joints already reach
    from invcal import puma560
    from invcal.model.rotations import quaternion_from_matrix

    q_rows = np.array([[float(r[header.index(c)]) for c in Q] for r in rows[TARGET_ROWS:2 * TARGET_ROWS]])
    T = puma560().fk(q_rows)
    quat = quaternion_from_matrix(T[:, :3, :3])
    (d / "targets_q.csv").write_text(_csv_text(
        ["point_id"] + Q + P + R,
        [[r[header.index("point_id")], *map(repr, map(float, q_rows[k])), *map(repr, map(float, T[k, :3, 3])),
          *map(repr, map(float, quat[k]))] for k, r in enumerate(rows[TARGET_ROWS:2 * TARGET_ROWS])]))
    ident = str(d / "id" / "identified.toml")
    steps = [
        ["fit", "pisigma", "--robot", "puma560", "--identified", ident, "--measurements", str(d / "m.csv"),
         "--out", str(d / "p.json"), "--epochs", EPOCHS],
        ["fit", "hybrid", "--robot", "puma560", "--identified", ident, "--measurements", str(d / "m.csv"),
         "--out", str(d / "h.json"), "--epochs", EPOCHS],
        ["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--targets",
         str(d / "targets.csv"), "--out", str(d / "c.csv"), "--frame", "instrument"],
        ["simulate", "--out", str(d / "after.csv"), "--joints", str(d / "c.csv"), "--repeat", "2", "--seed", "5"],
    ]
    for argv in steps:
        run = run_cli(argv)
        assert run.status == 0, (argv, run.stderr)
    examples = tmp_path_factory.mktemp("fuzz_examples")
    report = examples / "fuzz_failures.md"
    report.write_text("# invcal fuzz failures\n\n")
    return {"dir": d, "examples": examples, "report": report, "identified": d / "id" / "identified.toml",
            "text": {name: (d / name).read_bytes() for name in
                     ("m.csv", "tracker.csv", "r.toml", "targets.csv", "targets_q.csv", "p.json", "h.json", "c.csv",
                      "after.csv")} | {"identified.toml": (d / "id" / "identified.toml").read_bytes()}}


# ------------------------------------------------------------------------------------------------ CSV mutations


@dataclass
class Mutation:
    content: bytes
    kind: str          #: short label (dedups faults)
    description: str   #: what was changed, for the repro
    expect: str        #: "refuse" (exit 2), "accept" (exit 0) or "any"
    where: tuple = ()  #: (data row, column or None) the refusal must name, where one cell or row is wrong


@dataclass(frozen=True)
class CsvRole:
    """What a CSV is to the command that reads it.

    ``measurements``: q1_rad.. and x_mm.. required, quaternion all or none, point_id needed by evaluate;
    ``targets``: x_mm.. and the quaternion required, joints all or none, point_id needed by evaluate;
    ``joints`` (simulate --joints): q1_rad.. required, everything else ignored, a row with all joints empty
    is skipped (one empty or NaN joint is refused).
    """

    name: str
    command: str

    def numeric(self, header):
        cols = Q if self.name == "joints" else Q + P + R
        return [c for c in header if c in cols]

    def required(self, c, header):
        if self.name == "joints":
            return c in Q
        if c in P or c in Q or c in R:
            return True
        return c == "point_id" and self.command == "evaluate"


NAN_LIKE = ["nan", "NaN", "-nan", ""]
INF_LIKE = ["inf", "-inf", "Infinity", "1e309", "-1e400"]
TEXT = ["abc", "1.2.3", "0x1A", "1,5", "None", "--1", "1e", "\u00bd", "12mm", "true"]
HUGE = ["1e300", "-1e300", "1.7976931348623157e308", "1e20", "-1e20"]

CSV_KINDS = ["delete_column", "rename_column", "duplicate_column", "bad_cell", "metres", "degrees_under_rad",
             "proper_degrees", "radians_under_deg", "quat_norm", "quat_negate", "quat_tiny", "duplicate_row",
             "shuffle_rows", "few_rows", "header_only", "empty", "bom", "crlf", "bom_crlf", "semicolon", "tab",
             "semicolon_decimal_comma", "empty_joints_row", "outlier_row", "shuffled_column",
             "truncate", "drop_quaternion", "extra_field", "missing_field", "non_utf8", "nul_byte",
             "outside_limits", "extra_column", "shuffle_columns", "pad_values", "quote_values", "blank_lines",
             "comment_line", "extra_joint_column"]


def _puma_limits():
    from invcal import puma560

    r = puma560()
    return r.lower, r.upper


def csv_mutation(data, clean: bytes, role: CsvRole, kinds=CSV_KINDS) -> Mutation:
    """One malformed (or equivalent) variant of a clean CSV, with what the command must do with it."""
    text = clean.decode()
    header, rows = _csv_rows(text)
    kind = data.draw(st.sampled_from(kinds), label="csv mutation")
    meas_or_targets = role.name != "joints"
    has = lambda cols: [c for c in cols if c in header]
    row = data.draw(st.integers(0, len(rows) - 1), label="row")
    label = f"{kind} [{role.name}]"

    def out(t, desc, expect, lab=None, where=()):
        b = t if isinstance(t, bytes) else t.encode()
        return Mutation(b, lab or label, desc, expect, where)

    def rewrite(h, rs, desc, expect, lab=None, where=(), **kw):
        return out(_csv_text(h, rs, **kw), desc, expect, lab, where)

    if kind in ("delete_column", "rename_column"):
        c = data.draw(st.sampled_from(header), label="column")
        k = header.index(c)
        if kind == "delete_column":
            expect = "refuse" if role.required(c, header) else "accept"
            return rewrite(header[:k] + header[k + 1:], [r[:k] + r[k + 1:] for r in rows], f"column {c} deleted",
                           expect, f"{label} {'required' if expect == 'refuse' else 'optional'}")
        new = data.draw(st.sampled_from([c.upper(), c + "_", c.replace("_", ""), "X" + c, f" {c} "]), label="name")
        if new == c:
            new = "X" + c
        expect = "accept" if new.strip() == c else ("refuse" if role.required(c, header) else "accept")
        return rewrite([new if h == c else h for h in header], rows, f"column {c} renamed {new!r}", expect,
                       f"{label} {'required' if role.required(c, header) else 'optional'}")
    if kind == "duplicate_column":
        c = data.draw(st.sampled_from(header), label="column")
        k = header.index(c)
        return rewrite(header + [c], [r + [r[k]] for r in rows], f"column {c} appears twice (copy appended)",
                       "refuse")
    if kind == "bad_cell":
        c = data.draw(st.sampled_from(role.numeric(header)), label="column")
        group = data.draw(st.sampled_from(["nan", "inf", "text", "huge"]), label="group")
        value = data.draw(st.sampled_from({"nan": NAN_LIKE, "inf": INF_LIKE, "text": TEXT, "huge": HUGE}[group]),
                          label="value")
        k = header.index(c)
        rs = [list(r) for r in rows]
        rs[row][k] = value
        expect = "refuse"  # (--joints: a row is skipped only when ALL its joints are empty; one NaN is refused)
        return rewrite(header, rs, f"row {row + 1} column {c} = {value!r}", expect, f"{label} {group}",
                       (row + 1, c))
    if kind == "metres":
        rs = [[f"{float(v) / 1000.0!r}" if h in P else v for h, v in zip(header, r)] for r in rows]
        return rewrite(header, rs, "x_mm, y_mm, z_mm divided by 1000 (metres)", "refuse" if meas_or_targets
                       else "accept")
    if kind in ("degrees_under_rad", "proper_degrees", "radians_under_deg"):
        if not has(Q):
            return csv_mutation(data, clean, role, [k for k in kinds if k not in
                                                    ("degrees_under_rad", "proper_degrees", "radians_under_deg")])
        convert = kind != "radians_under_deg"
        rename = kind != "degrees_under_rad"
        rs = [[f"{math.degrees(float(v))!r}" if h in Q and convert else v for h, v in zip(header, r)] for r in rows]
        h2 = [h.replace("_rad", "_deg") if h in Q and rename else h for h in header]
        desc = {"degrees_under_rad": "q1_rad ... q6_rad values in degrees",
                "proper_degrees": "joint columns q1_deg ... q6_deg, values in degrees",
                "radians_under_deg": "joint columns renamed q1_deg ..., values left in radians"}[kind]
        expect = {"degrees_under_rad": "refuse", "proper_degrees": "accept" if meas_or_targets else "refuse",
                  "radians_under_deg": "any"}[kind]
        return rewrite(h2, rs, desc, expect)
    if kind in ("quat_norm", "quat_negate", "quat_tiny", "drop_quaternion"):
        if not has(R):
            return csv_mutation(data, clean, role, [k for k in kinds if not k.startswith(("quat", "drop_q"))])
        if kind == "drop_quaternion":
            keep = [k for k, h in enumerate(header) if h not in R]
            if role.name == "measurements":
                expect = "refuse" if role.command == "fit" else "accept"
            else:
                expect = "refuse" if role.name == "targets" else "accept"
            return rewrite([header[k] for k in keep], [[r[k] for k in keep] for r in rows],
                           "qw, qx, qy, qz deleted (position-only)", expect, f"{label} {role.command}")
        factor = {"quat_norm": 1.001, "quat_negate": -1.0, "quat_tiny": 1.0 + 1e-9}[kind]
        rs = [list(r) for r in rows]
        rs[row] = [f"{float(v) * factor!r}" if h in R else v for h, v in zip(header, rs[row])]
        expect = "refuse" if kind == "quat_norm" and meas_or_targets else "accept"
        return rewrite(header, rs, f"row {row + 1}: quaternion multiplied by {factor!r}", expect,
                       where=(row + 1, "qw") if expect == "refuse" else ())
    if kind == "duplicate_row":
        rs = rows[: row + 1] + [rows[row]] + rows[row + 1:]
        return rewrite(header, rs, f"row {row + 1} repeated as row {row + 2}", "refuse" if meas_or_targets
                       else "accept", where=(row + 2, None) if meas_or_targets else ())
    if kind == "shuffle_rows":
        perm = data.draw(st.permutations(range(len(rows))), label="order")
        return rewrite(header, [rows[k] for k in perm], "rows shuffled", "accept")
    if kind == "few_rows":
        k = data.draw(st.integers(1, 3), label="rows kept")
        if role.name == "measurements":
            expect = {"identify": "any", "fit": "refuse"}.get(role.command, "accept")
        else:
            expect = "refuse" if role.command == "evaluate" else "accept"
        return rewrite(header, rows[:k], f"only the first {k} data rows kept", expect, f"{label} {role.command}")
    if kind == "header_only":
        return rewrite(header, [], "header line only, no data rows", "refuse")
    if kind == "empty":
        t = data.draw(st.sampled_from(["", "\n", "  \n\n", "\ufeff"]), label="content")
        return out(t, f"file content {t!r}", "refuse")
    if kind in ("bom", "crlf", "bom_crlf"):
        t = text.replace("\n", "\r\n") if "crlf" in kind else text
        t = ("\ufeff" + t) if "bom" in kind else t
        return out(t, {"bom": "UTF-8 BOM added", "crlf": "CRLF line ends",
                       "bom_crlf": "UTF-8 BOM and CRLF line ends"}[kind], "accept")
    if kind in ("semicolon", "tab"):  # the header decides the separator (invcal.measure.measurements.DELIMITERS)
        return rewrite(header, rows, f"{kind}-delimited", "accept", delimiter=";" if kind == "semicolon" else "\t")
    if kind == "semicolon_decimal_comma":  # a spreadsheet's export in a decimal-comma locale: the point is always '.'
        rs = [[v.replace(".", ",") if h in role.numeric(header) else v for h, v in zip(header, r)] for r in rows]
        return rewrite(header, rs, "semicolon-delimited with decimal commas (0,25)", "refuse", delimiter=";")
    if kind == "outlier_row":  # plausible numbers, wrong by 1.5 m: within the reach check, out of the robot's reach
        rs = [list(r) for r in rows]
        k = header.index("x_mm")
        rs[row][k] = repr(float(rs[row][k]) + 1500.0)
        return rewrite(header, rs, f"row {row + 1}: x_mm + 1500", "any")
    if kind == "shuffled_column":  # every value plausible, the rows no longer consistent
        c = data.draw(st.sampled_from(role.numeric(header)), label="column")
        perm = data.draw(st.permutations(range(len(rows))), label="order")
        k = header.index(c)
        rs = [list(r) for r in rows]
        for r, src in zip(rs, perm):
            r[k] = rows[src][k]
        return rewrite(header, rs, f"column {c} shuffled across rows", "any")
    if kind == "empty_joints_row":
        if not has(Q):
            return csv_mutation(data, clean, role, [k for k in kinds if k != "empty_joints_row"])
        rs = [list(r) for r in rows]
        rs[row] = ["" if h in Q else v for h, v in zip(header, rs[row])]
        return rewrite(header, rs, f"row {row + 1}: every joint cell empty", "accept" if role.name == "joints"
                       else "refuse")
    if kind == "truncate":
        cut = data.draw(st.integers(1, len(clean) - 1), label="cut at byte")
        return out(clean[:cut], f"truncated after byte {cut} of {len(clean)}", "any")
    if kind in ("extra_field", "missing_field"):
        rs = [list(r) for r in rows]
        rs[row] = rs[row] + ["1"] if kind == "extra_field" else rs[row][:-1]
        more = "one field more" if kind == "extra_field" else "one field less"
        return rewrite(header, rs, f"row {row + 1} has {more}",
                       "refuse", where=(row + 1, None))
    if kind in ("non_utf8", "nul_byte"):
        if "point_id" not in header:
            return csv_mutation(data, clean, role, [k for k in kinds if k not in ("non_utf8", "nul_byte")])
        k = header.index("point_id")
        rs = [list(r) for r in rows]
        marker = "\x00" if kind == "nul_byte" else "@@LATIN1@@"
        rs[row][k] = rs[row][k] + marker
        b = _csv_text(header, rs).encode().replace(b"@@LATIN1@@", b"\xe9")
        byte = "0x00" if kind == "nul_byte" else "0xe9 (latin-1 e-acute)"
        return out(b, f"row {row + 1} point_id ends in byte {byte}",
                   "refuse" if kind == "non_utf8" else "any")
    if kind == "outside_limits":
        if not has(Q):
            return csv_mutation(data, clean, role, [k for k in kinds if k != "outside_limits"])
        j = data.draw(st.integers(0, 5), label="joint")
        _, upper = _puma_limits()
        value = float(upper[j]) + 0.05
        rs = [list(r) for r in rows]
        rs[row][header.index(Q[j])] = repr(value)
        return rewrite(header, rs, f"row {row + 1} column {Q[j]} = {value!r} (upper limit {float(upper[j])!r})",
                       "refuse", where=(row + 1, Q[j]))
    if kind == "extra_column":
        return rewrite(header + ["temperature_C"], [r + ["21.5"] for r in rows], "extra column temperature_C",
                       "accept")
    if kind == "shuffle_columns":
        perm = data.draw(st.permutations(range(len(header))), label="column order")
        return rewrite([header[k] for k in perm], [[r[k] for k in perm] for r in rows], "columns reordered",
                       "accept")
    if kind == "pad_values":
        return rewrite([f" {h} " for h in header], [[f" {v} " for v in r] for r in rows],
                       "every header name and field padded with spaces", "accept")
    if kind == "quote_values":
        return rewrite(header, rows, "every field quoted", "accept", quoting=csv.QUOTE_ALL)
    if kind == "blank_lines":
        t = _csv_text(header, rows).replace("\n", "\n\n")
        return out(t, "a blank line after every line", "accept")
    if kind == "comment_line":
        lines = text.split("\n")
        return out("\n".join(lines[:1] + ["# measured 2024-01-01"] + lines[1:]), "comment line after the header",
                   "any")
    if kind == "extra_joint_column":
        return rewrite(header + ["q7_rad"], [r + ["0.1"] for r in rows], "extra column q7_rad (a 7th joint)",
                       "refuse" if meas_or_targets else "any")
    raise AssertionError(kind)


# ------------------------------------------------------------------------------------------------ TOML mutations

TOML_KINDS = ["delete_key", "misspell_key", "wrong_type", "nonfinite", "huge", "swap_limits", "empty_joint",
              "delete_joint", "duplicate_joint", "duplicate_key", "joint_as_table", "unknown_top_key",
              "unknown_table", "both_units", "empty", "bom", "crlf", "truncate", "non_utf8", "bad_base_quaternion",
              "tool_point_type", "int_values", "tool_as_array", "degrees_under_rad"]


def _toml_entries(lines):
    """(line index, table, key) of every ``key = value`` line; tables 'top', 'joint N', 'base', 'tool'."""
    table, joint, entries = "top", 0, []
    for k, line in enumerate(lines):
        s = line.strip()
        if s.startswith("[[joint]]"):
            joint += 1
            table = f"joint {joint}"
        elif s.startswith("["):
            table = s.strip("[]").split("]")[0].strip("[] ")
        elif "=" in s and not s.startswith("#"):
            entries.append((k, table, s.split("=")[0].strip()))
    return entries


def _joint_blocks(lines):
    """(start, end) line ranges of each [[joint]] table."""
    starts = [k for k, line in enumerate(lines) if line.strip().startswith("[[joint]]")]
    ends = []
    for s in starts:
        e = s + 1
        while e < len(lines) and not lines[e].strip().startswith("["):
            e += 1
        ends.append(e)
    return list(zip(starts, ends))


def toml_mutation(data, clean: bytes, paired: bool, kinds=TOML_KINDS) -> Mutation:
    """A broken robot file; ``paired``: the command pairs it with 6-joint data (a joint count change is refused)."""
    text = clean.decode()
    lines = text.split("\n")
    entries = _toml_entries(lines)
    numeric = [e for e in entries if e[2] not in ("name", "convention", "point")]
    kind = data.draw(st.sampled_from(kinds), label="toml mutation")
    label = f"{kind} [robot file]"

    def out(t, desc, expect, lab=None):
        return Mutation(t if isinstance(t, bytes) else t.encode(), lab or label, desc, expect)

    def with_lines(ls, desc, expect, lab=None):
        return out("\n".join(ls), desc, expect, lab)

    if kind == "delete_key":
        k, table, key = data.draw(st.sampled_from(entries), label="key")
        required = table.startswith("joint") and key in ("a_mm", "d_mm", "alpha_rad", "alpha_deg")
        return with_lines(lines[:k] + lines[k + 1:], f"[{table}] key {key} deleted", "refuse" if required else "any",
                          f"{label} {'required' if required else 'optional'}")
    if kind == "misspell_key":
        k, table, key = data.draw(st.sampled_from(entries), label="key")
        variants = [key.replace("deg", "dgr").replace("rad", "rdn"), key.replace("_rad", "_dgr"), key + "s",
                    key.upper(), key.replace("_", "-"),
                    key[:-1], "_" + key]
        new = data.draw(st.sampled_from([v for v in variants if v != key]), label="new key")
        ls = list(lines)
        ls[k] = ls[k].replace(key, new, 1)  # all variants are valid bare keys (A-Z a-z 0-9 _ -)
        return with_lines(ls, f"[{table}] key {key} misspelt {new!r}", "refuse")
    if kind == "wrong_type":
        k, table, key = data.draw(st.sampled_from(entries), label="key")
        if key == "name":
            values = ["5", "true", "[1]"]
        elif key == "convention":
            values = ['"mdh"', '"DH"', "5"]
        elif key == "point":
            values = ['"yes"', "1"]
        else:
            values = ['"12.5"', "true", "[1.0, 2.0]", "{ x = 1 }", "1979-05-27", "'abc'", '""']
        value = data.draw(st.sampled_from(values), label="value")
        ls = list(lines)
        ls[k] = f"{key} = {value}"
        return with_lines(ls, f"[{table}] {key} = {value}", "refuse")
    if kind in ("nonfinite", "huge", "int_values", "degrees_under_rad"):
        pool = numeric
        if kind == "degrees_under_rad":
            pool = [e for e in numeric if e[2].endswith("_rad") and e[1].startswith("joint")]
        k, table, key = data.draw(st.sampled_from(pool), label="key")
        ls = list(lines)
        old = ls[k].split("=", 1)[1].strip()
        if kind == "nonfinite":
            value = data.draw(st.sampled_from(["nan", "inf", "-inf", "+inf", "-nan"]), label="value")
            expect = "refuse"
            if key.startswith("lower") and value == "-inf" or key.startswith("upper") and value in ("inf", "+inf"):
                expect = "accept"
        elif kind == "huge":
            value = data.draw(st.sampled_from(["1e308", "-1e308", "1e300", "5e-324"]), label="value")
            expect = "any"
        elif kind == "int_values":
            value = str(round(float(old))) if math.isfinite(float(old)) else old
            expect = "any" if float(value) != float(old) else "accept"
        else:
            value = repr(math.degrees(float(old)))
            expect = "any"
        ls[k] = f"{key} = {value}"
        lab = f"{label} {value}" if kind == "nonfinite" else label
        return with_lines(ls, f"[{table}] {key} = {value} (was {old})", expect, lab)
    blocks = _joint_blocks(lines)
    j = data.draw(st.integers(0, len(blocks) - 1), label="joint")
    start, end = blocks[j]
    if kind == "swap_limits":
        keys = {e[2]: e[0] for e in entries if e[1] == f"joint {j + 1}"}
        lo = next((keys[k] for k in ("lower_rad", "lower_deg") if k in keys), None)
        hi = next((keys[k] for k in ("upper_rad", "upper_deg") if k in keys), None)
        if lo is None or hi is None:
            return toml_mutation(data, clean, paired, [k for k in kinds if k != "swap_limits"])
        ls = list(lines)
        lv, hv = ls[lo].split("=", 1)[1], ls[hi].split("=", 1)[1]
        ls[lo], ls[hi] = ls[lo].split("=")[0] + "=" + hv, ls[hi].split("=")[0] + "=" + lv
        return with_lines(ls, f"joint {j + 1}: lower and upper limits swapped", "refuse")
    if kind == "empty_joint":
        ls = lines[: start + 1] + lines[end:]
        return with_lines(ls, f"joint {j + 1}: [[joint]] table emptied", "refuse")
    if kind == "delete_joint":
        return with_lines(lines[:start] + lines[end:], f"joint {j + 1} deleted (5 joints)",
                          "refuse" if paired else "any",
                          f"{label} {'paired' if paired else 'alone'}")
    if kind == "duplicate_joint":
        ls = lines[:end] + lines[start:end] + lines[end:]
        return with_lines(ls, f"joint {j + 1} repeated (7 joints)", "refuse" if paired else "any",
                          f"{label} {'paired' if paired else 'alone'}")
    if kind == "duplicate_key":
        k, table, key = data.draw(st.sampled_from(entries), label="key")
        return with_lines(lines[: k + 1] + [lines[k]] + lines[k + 1:], f"[{table}] key {key} given twice", "refuse")
    if kind == "joint_as_table":
        ls = list(lines)
        ls[start] = "[joint]"
        return with_lines(ls, f"joint {j + 1}: [joint] instead of [[joint]]", "refuse")
    if kind == "unknown_top_key":
        return with_lines(['units = "mm"'] + lines, 'unknown top-level key units = "mm"', "refuse")
    if kind == "unknown_table":
        return with_lines(lines + ["[joints]", "a_mm = 1.0"], "unknown table [joints]", "refuse")
    if kind == "both_units":
        ls = lines[:end] + ["alpha_deg = 0.0"] + lines[end:]
        return with_lines(ls, f"joint {j + 1}: alpha_deg added beside alpha_rad", "refuse")
    if kind == "empty":
        t = data.draw(st.sampled_from(["", "\n", "# robot\n", "   "]), label="content")
        return out(t, f"file content {t!r}", "refuse")
    if kind == "bom":
        return out("\ufeff" + text, "UTF-8 BOM added", "any")
    if kind == "crlf":
        return out(text.replace("\n", "\r\n"), "CRLF line ends", "accept")
    if kind == "truncate":
        cut = data.draw(st.integers(1, len(clean) - 1), label="cut at byte")
        return out(clean[:cut], f"truncated after byte {cut} of {len(clean)}", "any")
    if kind == "non_utf8":
        return out(clean.replace(b'name = "', b'name = "\xe9', 1), "byte 0xe9 (latin-1) in the name", "refuse")
    if kind == "bad_base_quaternion":
        if "[base]" in text:
            k = next(e[0] for e in entries if e[1] == "base" and e[2] == "qw")
            ls = list(lines)
            ls[k] = f"qw = {float(ls[k].split('=')[1]) * 1.01!r}"
            return with_lines(ls, "[base] qw multiplied by 1.01 (quaternion off unit norm)", "refuse")
        return out(text + "\n[base]\nqw = 0.5\n", "[base] with qw = 0.5 (quaternion off unit norm)", "refuse")
    if kind == "tool_point_type":
        if "[tool]" in text:
            return out(text.replace("point = true", 'point = "yes"') if "point = true" in text
                       else text + 'point = "yes"\n', '[tool] point = "yes"', "refuse")
        return out(text + '\n[tool]\npoint = "yes"\n', '[tool] point = "yes"', "refuse")
    if kind == "tool_as_array":
        if "[tool]" in text:
            return out(text.replace("[tool]", "[[tool]]"), "[[tool]] instead of [tool]", "refuse")
        return out(text + "\n[[tool]]\nx_mm = 1.0\n", "[[tool]] array table", "refuse")
    raise AssertionError(kind)


# ------------------------------------------------------------------------------------------------ JSON mutations

JSON_KINDS = ["delete_top", "delete_net", "bad_element", "huge_element", "shorten_array", "hyper_unknown_key",
              "hyper_bad_value", "top_type", "joints_wrong", "method_swap", "format_wrong", "sha_wrong", "truncate",
              "empty", "bom", "non_utf8", "weights_scaled", "zero_input_scale", "flat_weights"]
NET_ARRAYS = ["input_centre_rad", "input_mean", "input_scale", "output_scale_rad", "weights"]


def json_mutation(data, clean: bytes, kinds=JSON_KINDS) -> Mutation:
    doc = json.loads(clean)
    kind = data.draw(st.sampled_from(kinds), label="json mutation")
    label = f"{kind} [compensator file]"

    def dump(d, desc, expect, lab=None):
        return Mutation((json.dumps(d, indent=1) + "\n").encode(), lab or label, desc, expect)

    d = json.loads(clean)
    net = d["network"]
    if kind == "delete_top":
        key = data.draw(st.sampled_from(sorted(doc)), label="key")
        del d[key]
        required = key in ("format", "method", "joints", "identified_sha256", "network")
        return dump(d, f"key {key} deleted", "refuse" if required else "any",
                    f"{label} {'required' if required else 'optional'}")
    if kind == "delete_net":
        key = data.draw(st.sampled_from(sorted(net)), label="key")
        del net[key]
        required = key in NET_ARRAYS + ["hyper_parameters"]
        return dump(d, f"network key {key} deleted", "refuse" if required else "any",
                    f"{label} {'required' if required else 'optional'}")
    if kind in ("bad_element", "huge_element"):
        key = data.draw(st.sampled_from(NET_ARRAYS), label="array")
        value = (data.draw(st.sampled_from([float("nan"), float("inf"), float("-inf"), None, "abc", [], {}]),
                           label="value") if kind == "bad_element" else 1e308)
        arr = net[key]
        while isinstance(arr[0], list):
            arr = arr[0]
        arr[0] = value
        return dump(d, f"network {key}: first element {value!r}", "refuse" if kind == "bad_element" else "any",
                    f"{label} {type(value).__name__}")
    if kind == "shorten_array":
        key = data.draw(st.sampled_from(NET_ARRAYS), label="array")
        depth = data.draw(st.integers(0, 2), label="depth") if key == "weights" else 0
        arr = net[key]
        for _ in range(depth):
            arr = arr[0]
        arr.pop()
        return dump(d, f"network {key}: last element of level {depth} removed", "refuse")
    if kind == "hyper_unknown_key":
        net["hyper_parameters"]["momentum"] = 0.9
        return dump(d, "network hyper_parameters: unknown key momentum", "refuse")
    if kind == "hyper_bad_value":
        key = data.draw(st.sampled_from(sorted(net["hyper_parameters"])), label="key")
        net["hyper_parameters"][key] = data.draw(st.sampled_from(["six", -1, None]), label="value")
        return dump(d, f"network hyper_parameters {key} = {net['hyper_parameters'][key]!r}", "any")
    if kind == "top_type":
        value = data.draw(st.sampled_from([[], "compensator", 42, None]), label="document")
        return dump(value, f"the document is {value!r}", "refuse")
    if kind == "joints_wrong":
        d["joints"] = data.draw(st.sampled_from([7, 5, "6", None]), label="joints")
        return dump(d, f"joints = {d['joints']!r}", "refuse")
    if kind == "method_swap":
        d["method"] = "hybrid" if d["method"] == "pisigma" else "pisigma"
        return dump(d, f"method = {d['method']!r} (not the one given)", "refuse")
    if kind == "format_wrong":
        d["format"] = "invcal.compensator/2"
        return dump(d, "format = 'invcal.compensator/2'", "refuse")
    if kind == "sha_wrong":
        d["identified_sha256"] = "0" * 64
        return dump(d, "identified_sha256 of another file", "refuse")
    if kind == "truncate":
        cut = data.draw(st.integers(1, len(clean) - 1), label="cut at byte")
        try:
            same = json.loads(clean[:cut]) == doc
        except ValueError:
            same = False
        return Mutation(clean[:cut], label, f"truncated after byte {cut} of {len(clean)}",
                        "accept" if same else "refuse")
    if kind == "empty":
        return Mutation(b"", label, "empty file", "refuse")
    if kind == "bom":
        return Mutation("\ufeff".encode() + clean, label, "UTF-8 BOM added", "any")
    if kind == "non_utf8":
        return Mutation(clean.replace(b'"format"', b'"form\xe9t"', 1), label, "byte 0xe9 in a key", "refuse")
    if kind == "weights_scaled":
        net["weights"] = (np.array(net["weights"]) * 1e200).tolist()
        return dump(d, "network weights multiplied by 1e200", "any")
    if kind == "zero_input_scale":
        net["input_scale"] = [0.0] * len(net["input_scale"])
        return dump(d, "network input_scale all 0", "any")
    if kind == "flat_weights":
        net["weights"] = np.ravel(net["weights"]).tolist()
        return dump(d, "network weights flattened to one list", "refuse")
    raise AssertionError(kind)


# ------------------------------------------------------------------------------------------------ output paths

FILE_OUT_KINDS = ["new", "nested", "existing_file", "existing_dir", "under_file", "trailing_slash", "empty"]
DIR_OUT_KINDS = ["new", "nested", "existing_dir", "existing_dir_with_files", "existing_file", "under_file", "empty"]


def broken_out(case, data, root, name, is_dir=False, kinds=None):
    """Draw a kind of ``--out`` path for ``case`` (made in ``root``); returns the path to pass."""
    kind = data.draw(st.sampled_from(kinds or (DIR_OUT_KINDS if is_dir else FILE_OUT_KINDS)), label="out")
    out, case.expect = output_path(kind, root, name, is_dir)
    case.kind, case.mutation, case.meta["out"] = f"out {kind}", f"--out {out!r} ({kind})", out
    return out


def output_path(kind, root: Path, name: str, is_dir=False):
    """The ``--out`` value for a kind of output path (made in ``root``), and what the command must do with it."""
    if kind == "new":
        return name, "accept"
    if kind == "nested":
        return f"a/b/{name}", "accept"
    if kind == "existing_file":
        (root / name).write_text("keep me\n")
        return name, "refuse"
    if kind == "existing_dir":
        (root / name).mkdir()
        return name, "accept" if is_dir else "refuse"
    if kind == "existing_dir_with_files":
        (root / name).mkdir()
        (root / name / "identified.toml").write_text("old\n")
        (root / name / "evaluation.csv").write_text("old\n")
        return name, "accept"
    if kind == "under_file":
        (root / "plainfile").write_text("keep me\n")
        return f"plainfile/{name}", "refuse"
    if kind == "sidecar_exists":  # simulate's JSON record beside its CSV
        (root / name).with_suffix(".json").write_text("keep me\n")
        return name, "refuse"
    if kind == "trailing_slash":
        return f"newdir{os.sep}", "refuse"
    if kind == "empty":
        return "", "any" if is_dir else "refuse"
    raise AssertionError(kind)


# ------------------------------------------------------------------------------------------------ checks


@dataclass
class Case:
    command: str
    argv: list
    expect: str = "any"
    kind: str = ""
    mutation: str = ""
    mutated: str | None = None               #: the broken input file, relative to the example directory
    validate: Callable | None = None         #: (case, run, root) -> problems, for exit 0 (compensate: also 3)
    meta: dict = field(default_factory=dict)


TRACEBACK = re.compile(r"^\s*(Traceback \(most recent call last\)|[A-Za-z_][\w.]*(Error|Exception|Exit)\b:?)",
                       re.MULTILINE)
WARNING = re.compile(r"\b([A-Z]\w*Warning): ")
FRAME = re.compile(r'File "([^"]*invcal[/\\][^"]+)", line (\d+), in (\w+)')


def snapshot(root: Path) -> dict:
    out = {}
    for base, dirs, files in os.walk(root):
        for d in dirs:
            out[os.path.relpath(os.path.join(base, d), root)] = "dir"
        for f in files:
            p = os.path.join(base, f)
            out[os.path.relpath(p, root)] = hashlib.sha1(Path(p).read_bytes()).hexdigest()
    return out


def _traceback_cause(err):
    """'ExcType at invcal/x.py:func' of the traceback on stderr, or the first exception-like line."""
    exc_lines = [m.group(0).strip() for m in TRACEBACK.finditer(err) if not m.group(0).strip().startswith("Traceback")]
    frames = FRAME.findall(err)
    where = ""
    if frames:
        f, _, func = frames[-1]
        where = f" at {f.split('invcal' + os.sep, 1)[-1] if 'invcal' + os.sep in f else f}:{func}"
    return (exc_lines[-1].rstrip(":") if exc_lines else "Traceback") + where


def check(case: Case, run: Run, before: dict, after: dict, root: Path):
    """Every property of one example; returns (check, cause, message) of each violation."""
    problems = []
    s, err = run.status, run.stderr
    allowed = {0, 2} | ({1} if case.command == "identify" else set()) | ({3} if case.command == "compensate" else set())
    if s not in allowed:
        message = f"exit status {s}; documented for {case.command}: {sorted(allowed)}"
        problems.append(("exit status", f"exit {s}", message))
    crashed = bool(TRACEBACK.search(err))
    if crashed:  # one fault: its exit status 1 and the missing refusal are the traceback's consequences
        message = f"exit {s}; stderr shows a traceback (expected: {case.expect})"
        problems = [("traceback on stderr", _traceback_cause(err), message)]
    w = WARNING.findall(err)
    if w:
        problems.append(("python warning on stderr", w[0], "stderr shows a Python warning"))
    lines = [line for line in err.splitlines() if line.strip()]
    if s == 2:
        last = lines[-1] if lines else ""
        if not (last.startswith("invcal") and "error" in last):
            problems.append(("refusal message", "last stderr line is not 'invcal...error'",
                             f"last stderr line {last[:200]!r}"))
        elif any(not line.rstrip().endswith("...") for line in lines[:-1]):
            problems.append(("refusal message", "more than one line", f"{len(lines)} stderr lines"))
        elif case.mutated and Path(case.mutated).name not in last:
            problems.append(("refusal message", "does not name the broken file",
                             f"{Path(case.mutated).name} not in {last[:300]!r}"))
        elif case.expect == "refuse" and case.meta.get("names") and case.meta["names"] not in last:  # README: "(or the option ...)"
            problems.append(("refusal message", "does not name the option or file given",
                             f"{case.meta['names']} not in {last[:300]!r}"))
        elif case.meta.get("where") and case.expect == "refuse":  # README: "naming file, row and column"
            row, column = case.meta["where"]
            columns = R if column in R else [column]  # the quaternion is checked (and named) as one: qw
            if not re.search(rf"\brow {row}\b", last) or (column and not any(f"column {c}" in last for c in columns)):
                problems.append(("refusal message", "names another row or column than the wrong cell",
                                 f"the wrong cell is row {row}" + (f", column {column}" if column else "")
                                 + f"; the message: {last[:300]!r}"))
    if s == 0 and any(re.match(r"invcal[\w -]*: error", line) for line in lines):
        problems.append(("exit 0 with an error line", "", "stderr has 'invcal...: error' but the exit status is 0"))
    new = sorted(set(after) - set(before))
    changed = sorted(p for p in before if p in after and after[p] != before[p])
    removed = sorted(p for p in before if p not in after)
    if removed:
        problems.append(("deleted an existing file", "", f"removed {removed}"))
    partial = (case.command == "compensate" and s == 3) or (case.command == "identify" and s == 1)
    if s != 0 and not partial and (new or changed):
        problems.append(("failure left output behind", f"exit {s}", f"new {new}, changed {changed}"))
    if case.command == "identify" and s == 1:  # documented: DIR/report.md only
        out = Path(os.path.normpath(case.meta.get("out", "")))
        allowed = {str(out), str(out / "report.md")} | {str(p) for p in out.parents}
        extra = [p for p in new if p not in allowed]
        if extra or changed:
            problems.append(("failure left output behind", "exit 1", f"new {extra}, changed {changed}"))
    if case.expect == "refuse" and s != 2 and not crashed:
        problems.append(("bad input not refused", f"{case.kind} -> exit {s}", f"expected exit 2 for: {case.mutation}"))
    if case.expect == "accept" and s != 0 and not crashed:
        problems.append(("valid input not accepted", f"{case.kind} -> exit {s}",
                         f"expected exit 0 for: {case.mutation}"))
    if run.seconds > SLOW_SECONDS:
        problems.append(("slow", f"{case.kind}", f"took {run.seconds:.0f} s (small inputs: 10-40 rows)"))
    if case.validate is not None and (s == 0 or (s == 3 and case.command == "compensate")):
        try:
            for p in case.validate(case, run, root):
                problems.append((f"bad result with exit {s}", p.split(":")[0], p))
        except Exception as exc:  # noqa: BLE001 -- the validator could not even read what was written
            problems.append((f"bad result with exit {s}", "unreadable output", f"{type(exc).__name__}: {exc}"))
    return problems


class Failures:
    """Distinct faults of one test, each with its first (smallest) reproducing example and a count."""

    def __init__(self, name, inputs):
        self.name, self.inputs, self.seen, self.examples, self.seconds, self.kinds = name, inputs, {}, 0, [], set()

    def add(self, case, run, root, problems):
        self.examples += 1
        self.seconds.append((run.seconds, shlex.join(case.argv)))
        self.kinds.add(case.kind)
        for check_name, cause, message in problems:
            sig = (case.command, check_name, cause)
            record = self.seen.get(sig)
            size = len(" ".join(case.argv)) + len(case.mutation)
            if record is None or size < record["size"]:
                self.seen[sig] = {"size": size, "case": case, "run": run, "root": root, "message": message,
                                  "count": (record or {"count": 0})["count"]}
            self.seen[sig]["count"] += 1

    def text(self):
        indir = str(self.inputs["dir"])
        total = sum(t for t, _ in self.seconds)
        slowest = max(self.seconds, default=(0.0, ""))
        out = [(f"## {self.name}: {len(self.seen)} distinct faults in {self.examples} examples "
                f"({len(self.kinds)} kinds of input; {total:.1f} s in the commands; slowest {slowest[0]:.1f} s)\n")]
        for (command, check_name, cause), r in sorted(self.seen.items()):
            c, run = r["case"], r["run"]
            argv = shlex.join(a.replace(indir, "$IN") for a in c.argv)
            err = run.stderr.strip().splitlines()
            if "Traceback" in run.stderr:
                err = [line for line in err if line.strip()][-6:]
            else:
                err = err[-3:]
            out += [f"- **{command} / {check_name} / {cause}** ({r['count']} examples)",
                    f"  - repro (cwd {r['root']}): `invcal {argv}`",
                    f"  - input: {c.mutated or '(clean files)'}: {c.mutation or '-'} (expected: {c.expect})",
                    f"  - got: exit {run.status}; {r['message']}",
                    "  - stderr: " + " | ".join(line.strip()[:300] for line in err), ""]
        return "\n".join(out)

    def finish(self):
        with open(self.inputs["report"], "a") as fh:
            fh.write(self.text() + "\n")
        if self.seen:
            pytest.fail(f"{len(self.seen)} distinct faults (also in {self.inputs['report']}):\n\n" + self.text(),
                        pytrace=False)


def execute(case: Case, root: Path, failures: Failures):
    before = snapshot(root)
    with contextlib.chdir(root):
        run = run_cli(case.argv)
    after = snapshot(root)
    failures.add(case, run, root, check(case, run, before, after, root))


FILE_OPTIONS = ("--joints", "--targets", "--measurements", "--identified", "--robot", "--compensator")


def named(option, value):
    """What a refusal of this option must name: the option, or the file a file option was given."""
    if option in FILE_OPTIONS and value:
        return Path(value).name or None
    return option


def example_dir(inputs, command):
    return Path(tempfile.mkdtemp(prefix=command.replace(" ", "_") + "_", dir=inputs["examples"]))


def write_mutation(root, name, mutation: Mutation, case: Case):
    (root / name).write_bytes(mutation.content)
    case.mutated, case.mutation, case.expect, case.kind = name, mutation.description, mutation.expect, mutation.kind
    if mutation.where:
        case.meta["where"] = mutation.where


# ------------------------------------------------------------------------------------------------ validators


def _finite_cells(path, skip=()):
    """Problems: cells that read as numbers but are NaN/inf ('' is reported by the callers that need a value)."""
    problems = []
    with open(path, newline="") as fh:
        for r, row in enumerate(csv.DictReader(fh), start=1):
            for k, v in row.items():
                if k in skip or v is None:
                    continue
                try:
                    x = float(v)
                except ValueError:
                    continue
                if not math.isfinite(x):
                    problems.append(f"non-finite value: {path.name} row {r} column {k} = {v!r}")
                    return problems
    return problems


def _strict_json(path):
    def refuse(c):
        raise ValueError(f"non-finite value: {path.name} has {c}")
    return json.loads(path.read_text(), parse_constant=refuse)


def _delimiter(text):
    """The separator invcal reads: the first of ',', ';', tab found in the header line."""
    header = text.split("\n", 1)[0]
    return next((d for d in (",", ";", "\t") if d in header), ",")


def _data_rows(content: bytes):
    """Non-blank data rows of a CSV as invcal reads it (utf-8-sig, separator from the header)."""
    try:
        text = content.decode("utf-8-sig")
        rows = list(csv.reader(io.StringIO(text), delimiter=_delimiter(text)))
    except (UnicodeDecodeError, csv.Error):
        return None
    return [r for r in rows[1:] if r and any(f.strip() for f in r)]


def validate_simulate(case, run, root):
    from invcal import puma560
    from invcal.errors import InputError
    from invcal.measure.measurements import read_measurements

    out = root / case.meta["out"]
    if not out.is_file():
        return [f"no output file: exit 0 but {case.meta['out']} was not written"]
    rows = _data_rows(out.read_bytes())
    problems = []
    if not rows:
        return [f"header-only output: {case.meta['out']} has no data rows"]
    problems += _finite_cells(out)
    try:
        read_measurements(out, puma560())
    except InputError as exc:
        problems.append(f"own output refused by the measurement reader: {exc}")
    sidecar = out.with_suffix(".json")
    if not sidecar.is_file():
        problems.append(f"no sidecar: {sidecar.name} not written")
    else:
        try:
            record = _strict_json(sidecar)
            if isinstance(record, dict) and record.get("rows") not in (None, len(rows)):
                problems.append(f"row count: the sidecar says rows = {record['rows']}, the file has {len(rows)}")
        except ValueError as exc:
            problems.append(f"sidecar JSON: {exc}")
    said = re.search(r"\((\d+) measurements", run.stdout)
    if said and int(said.group(1)) != len(rows):
        problems.append(f"row count: stdout says {said.group(1)} measurements, the file has {len(rows)}")
    expected = case.meta.get("expected_rows")
    if expected is not None and len(rows) != expected:
        problems.append(f"row count: {len(rows)} measurements written, {expected} expected (rows with finite joints "
                        f"x --repeat)")
    return problems


def validate_compensate(case, run, root):
    out = root / case.meta["out"]
    if not out.is_file():
        return [f"no output file: exit {run.status} but {case.meta['out']} was not written"]
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return ["header-only output: no rows"]
    problems = []
    expected = case.meta.get("target_rows")
    if expected is not None and len(rows) != expected:
        problems.append(f"row count: {len(rows)} rows written for {expected} targets")
    statuses = [r.get("status") for r in rows]
    if run.status == 0 and any(s not in SUCCESS for s in statuses):
        problems.append(f"exit 0 with uncompensated rows: statuses {sorted(set(statuses))}")
    if run.status == 3:
        if all(s in SUCCESS for s in statuses):
            problems.append("exit 3 but every row is ok/converged")
        if "not compensated" not in run.stderr:
            problems.append("exit 3 without the count on stderr")
    for k, r in enumerate(rows, start=1):
        if r.get("status") in SUCCESS:
            for c in Q + [f"d{c}" for c in Q] + ["predicted_position_mm"]:
                try:
                    ok = math.isfinite(float(r.get(c) or "nan"))
                except ValueError:
                    ok = False
                if not ok:
                    problems.append(f"NaN in a compensated row: row {k} status {r['status']} column {c} = {r.get(c)!r}")
                    return problems
            for j in range(1, 7):
                dq, q, q0 = (float(r[f"{p}{j}{s}"]) for p, s in (("dq", "_rad"), ("q", "_rad"), ("q", "_nominal_rad")))
                if abs(dq - (q - q0)) > 1e-9:
                    problems.append(f"dq is not q - q_nominal: row {k} dq{j}_rad {dq!r}, q {q!r}, nominal {q0!r}")
                    return problems
            if r["status"] == "converged" and float(r["predicted_position_mm"]) > 1.0:
                problems.append(f"converged row misses its target: row {k} predicted_position_mm "
                                f"{r['predicted_position_mm']}")
                return problems
        else:  # documented: the row keeps its nominal joint values (empty where there are none)
            for j in range(1, 7):
                if (r.get(f"q{j}_rad") or "") != (r.get(f"q{j}_nominal_rad") or ""):
                    try:
                        same = float(r[f"q{j}_rad"]) == float(r[f"q{j}_nominal_rad"])
                    except (TypeError, ValueError):
                        same = False
                    if not same:
                        problems.append(f"uncompensated row does not keep its nominal joints: row {k} status "
                                        f"{r['status']} q{j}_rad {r.get(f'q{j}_rad')!r}, nominal "
                                        f"{r.get(f'q{j}_nominal_rad')!r}")
                        return problems
    return problems


def validate_identify(case, run, root):
    from invcal import DHRobot

    out = root / case.meta["out"]
    names = ["identified.toml", "parameters.csv", "residuals.csv", "report.md"]
    missing = [n for n in names if not (out / n).is_file()]
    if missing:
        return [f"missing output: {missing}"]
    problems = []
    robot = DHRobot.load(out / "identified.toml")
    if robot.n != 6:
        problems.append(f"identified robot: {robot.n} joints")
    for n in ("parameters.csv", "residuals.csv"):
        if not _data_rows((out / n).read_bytes()):
            problems.append(f"header-only output: {n}")
        problems += _finite_cells(out / n)
    expected = case.meta.get("measurement_rows")
    residuals = _data_rows((out / "residuals.csv").read_bytes()) or []
    if expected is not None and len(residuals) != expected:
        problems.append(f"row count: residuals.csv has {len(residuals)} rows for {expected} measurements")
    text = (out / "identified.toml").read_text()
    if re.search(r"=\s*[+-]?(nan|inf)\b", text):
        problems.append("non-finite value in identified.toml")
    return problems


def validate_fit(case, run, root):
    out = root / case.meta["out"]
    if not out.is_file():
        return [f"no output file: {case.meta['out']}"]
    doc = _strict_json(out)
    problems = []
    values = np.array(doc["network"]["weights"], dtype=float)
    if values.size == 0 or not np.all(np.isfinite(values)):
        problems.append("non-finite value: network weights")
    ident = root / case.meta["identified"]
    if doc.get("identified_sha256") != hashlib.sha256(ident.read_bytes()).hexdigest():
        problems.append("identified_sha256 is not the identified file's")
    return problems


def validate_evaluate(case, run, root):
    problems = []
    if re.search(r"\b(nan|inf)\b", run.stdout, re.IGNORECASE):
        problems.append("non-finite value in the printed summary")
    out = case.meta.get("out")
    if out is None:
        return problems
    out = root / out
    missing = [n for n in ("evaluation.csv", "iso9283.csv", "evaluation.md") if not (out / n).is_file()]
    if missing:
        return problems + [f"missing output: {missing}"]
    rows = _data_rows((out / "evaluation.csv").read_bytes())
    if not rows:
        problems.append("header-only output: evaluation.csv")
    expected = case.meta.get("measurement_rows")
    if expected is not None and rows is not None and len(rows) != expected:
        problems.append(f"row count: evaluation.csv has {len(rows)} rows for {expected} measurements")
    problems += _finite_cells(out / "evaluation.csv", skip=("orientation_error_deg",) if case.meta.get("position_only")
                              else ())
    return problems


def validate_urdf(case, run, root):
    out = root / case.meta["out"]
    if not out.is_file():
        return [f"no output file: {case.meta['out']}"]
    text = out.read_text()
    problems = []
    ET.fromstring(text)
    if re.search(r'"[^"]*\b(nan|inf)\b[^"]*"', text, re.IGNORECASE):
        problems.append("non-finite value in the URDF")
    n = text.count('type="revolute"')
    if n != case.meta["joints"]:
        problems.append(f"joint count: {n} revolute joints in the URDF for a {case.meta['joints']}-joint robot")
    return problems


def validate_show(case, run, root):
    problems = []
    if "revolute joints" not in run.stdout:
        problems.append("no D-H table printed")
    if re.search(r"\b(nan|inf)\b", run.stdout, re.IGNORECASE):
        problems.append("non-finite value in the printed table")
    return problems


def validate_export(case, run, root):
    from invcal import DHRobot
    from invcal.model.builtin import BUILTIN_ROBOTS

    out = root / case.meta["out"]
    if not out.is_file():
        return [f"no output file: {case.meta['out']}"]
    robot = DHRobot.load(out)
    ref = BUILTIN_ROBOTS[case.meta["name"]]()
    if not np.array_equal(robot.parameter_table, ref.parameter_table):
        return ["robot file differs from the built-in robot"]
    return []


def _robot_joints(content: bytes):
    """Number of joints of a robot file, or None when invcal does not read it."""
    from invcal.errors import InputError
    from invcal.model.robotfile import robot_from_dict

    try:
        import tomllib

        return robot_from_dict(tomllib.loads(content.decode())).n
    except (InputError, ValueError, UnicodeDecodeError):
        return None


# ------------------------------------------------------------------------------------------------ baseline


def test_clean_inputs_are_accepted(inputs):
    """The oracle's ground: every command on the clean inputs exits 0 with a sound result."""
    d, failures = inputs["dir"], Failures("clean inputs", inputs)
    ident = str(inputs["identified"])
    cases = [
        Case("robot show", ["robot", "show", str(d / "r.toml")], "accept", validate=validate_show),
        Case("robot show", ["robot", "show", ident], "accept", validate=validate_show),
        Case("export-urdf", ["export-urdf", ident, "x.urdf"], "accept", validate=validate_urdf,
             meta={"out": "x.urdf", "joints": 6}),
        Case("simulate", ["simulate", "--out", "s.csv", "--joints", str(d / "c.csv")], "accept",
             validate=validate_simulate, meta={"out": "s.csv", "expected_rows": TARGET_ROWS}),
        Case("identify", ["identify", str(d / "r.toml"), str(d / "tracker.csv"), "--out", "idt"], "accept",
             validate=validate_identify, meta={"out": "idt"}),
        Case("evaluate", ["evaluate", "--robot", "puma560", "--identified", ident, "--targets", str(d / "targets.csv"),
                          "--measurements", str(d / "after.csv"), "--frame", "instrument", "--out", "ev"], "accept",
             validate=validate_evaluate, meta={"out": "ev", "measurement_rows": 2 * TARGET_ROWS}),
    ]
    for method in ("kinematic", "newton", "optimisation", "hopfield", "pisigma", "hybrid"):
        for targets in ("targets.csv", "targets_q.csv"):
            extra = {"pisigma": ["--compensator", str(d / "p.json")],
                     "hybrid": ["--compensator", str(d / "h.json")]}.get(method, [])
            cases.append(Case("compensate", ["compensate", "--robot", "puma560", "--identified", ident, "--method",
                                             method, "--targets", str(d / targets), "--out", f"c_{method}_{targets}",
                                             "--frame", "instrument"] + extra, "accept",
                              validate=validate_compensate, meta={"out": f"c_{method}_{targets}",
                                                                  "target_rows": TARGET_ROWS}))
    for case in cases:
        execute(case, example_dir(inputs, "clean"), failures)
    failures.finish()


# ------------------------------------------------------------------------------------------------ the fuzz tests


def test_fuzz_robot_show(inputs):
    failures = Failures("robot show", inputs)

    @fuzz_settings(100)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "robot show")
        source = data.draw(st.sampled_from(["r.toml", "identified.toml", "argument"]), label="input")
        case = Case("robot show", [], validate=validate_show)
        if source == "argument":
            arg = data.draw(st.sampled_from(["PUMA560", "puma560 ", "puma", "", ".", "missing.toml", "m.csv",
                                             "p.json"]), label="argument")
            if arg in ("m.csv", "p.json"):
                (root / arg).write_bytes(inputs["text"][arg])
                case.mutated = arg
            case.argv, case.expect, case.kind, case.mutation = ["robot", "show", arg], "refuse", "argument", repr(arg)
        else:
            write_mutation(root, "bad_robot.toml", toml_mutation(data, inputs["text"][source], paired=False), case)
            case.argv = ["robot", "show", "bad_robot.toml"]
        execute(case, root, failures)

    run()
    failures.finish()


def test_fuzz_robot_export(inputs):
    failures = Failures("robot export", inputs)

    @fuzz_settings(30)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "robot export")
        name = data.draw(st.sampled_from(["puma560", "puma560_actual", "puma", "PUMA560", "", "puma560 "]),
                         label="name")
        kind = data.draw(st.sampled_from(FILE_OUT_KINDS), label="out")
        out, expect = output_path(kind, root, "r.toml")
        if name not in ("puma560", "puma560_actual"):
            expect = "refuse"
        label = f"name {name!r}" if name not in ("puma560", "puma560_actual") else f"out {kind}"
        case = Case("robot export", ["robot", "export", name, out], expect, label,
                    f"NAME {name!r}, OUT {out!r} ({kind})", validate=validate_export, meta={"out": out, "name": name})
        execute(case, root, failures)

    run()
    failures.finish()


def test_fuzz_export_urdf(inputs):
    failures = Failures("export-urdf", inputs)

    @fuzz_settings(100)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "export-urdf")
        source = data.draw(st.sampled_from(["identified.toml", "r.toml", "out path", "argument"]), label="input")
        case = Case("export-urdf", [], validate=validate_urdf)
        if source == "argument":
            arg, expect = data.draw(st.sampled_from([("puma560", "accept"), ("puma560_actual", "accept"),
                                                     ("PUMA560", "refuse"), ("", "refuse"), (".", "refuse"),
                                                     ("missing.toml", "refuse"), ("m.csv", "refuse"),
                                                     ("p.json", "refuse")]), label="argument")
            if arg in ("m.csv", "p.json"):
                (root / arg).write_bytes(inputs["text"][arg])
                case.mutated = arg
            case.argv = ["export-urdf", arg, "robot.urdf"]
            case.expect, case.kind, case.mutation, case.meta = expect, "argument", repr(arg), {"out": "robot.urdf",
                                                                                              "joints": 6}
        elif source == "out path":
            case.meta["joints"] = 6
            case.argv = ["export-urdf", str(inputs["identified"]), broken_out(case, data, root, "robot.urdf")]
        else:
            write_mutation(root, "bad_robot.toml", toml_mutation(data, inputs["text"][source], paired=False), case)
            case.argv = ["export-urdf", "bad_robot.toml", "robot.urdf"]
            case.meta = {"out": "robot.urdf", "joints": _robot_joints((root / "bad_robot.toml").read_bytes())}
        execute(case, root, failures)

    run()
    failures.finish()


SIMULATE_OPTIONS = {
    "--points": [("random:0", "refuse"), ("random:-3", "refuse"), ("random:x", "refuse"), ("random:", "refuse"),
                 ("random", "refuse"), ("grid:2", "refuse"), ("", "refuse"), ("RANDOM:5", "refuse"),
                 ("random:1.5", "refuse"), ("random:1e3", "refuse"), ("random:1", "accept"), ("random:3", "accept"),
                 ("grid", "accept")],
    "--scale": [("100", "any"), ("0", "refuse"), ("-1", "refuse"), ("nan", "refuse"), ("-inf", "refuse"),
                ("inf", "any"), ("1e-9", "any"), ("1e308", "any"), ("abc", "refuse"), ("0.5", "accept"), ("3", "any")],
    "--repeat": [("0", "refuse"), ("-1", "refuse"), ("abc", "refuse"), ("1.5", "refuse"), ("3", "accept")],
    "--seed": [("-1", "refuse"), ("abc", "refuse"), ("1e3", "refuse"), ("123456789012345678901234567890", "accept")],
    "--instrument": [("laser", "refuse"), ("tracker", "accept"), ("CMM", "refuse")],
    "--setup-seed": [("-5", "refuse"), ("x", "refuse")],
    # +repeat: with --repeat 2; a noise-free robot repeats identically (no ISO 9283 RP), so simulate refuses it
    "--geometric-only": [(None, "accept"), ("+repeat", "refuse")],
    "--joints": [("missing.csv", "refuse"), (".", "refuse"), ("$IN/m.csv", "accept"), ("$IN/r.toml", "refuse")],
}


def test_fuzz_simulate(inputs):
    failures = Failures("simulate", inputs)
    d = inputs["dir"]

    @fuzz_settings(160)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "simulate")
        what = data.draw(st.sampled_from(["joints file", "joints file", "option", "option", "out path"]), label="what")
        case = Case("simulate", [], validate=validate_simulate, meta={"out": "s.csv"})
        base = ["simulate", "--out", "s.csv", "--points", "random:20", "--seed", "3"]
        if what == "joints file":
            write_mutation(root, "bad_joints.csv", csv_mutation(data, inputs["text"]["c.csv"],
                                                                CsvRole("joints", "simulate")), case)
            repeat = data.draw(st.sampled_from(["1", "2"]), label="repeat")
            case.argv = ["simulate", "--out", "s.csv", "--joints", "bad_joints.csv", "--seed", "3", "--repeat", repeat]
            rows = _joint_rows((root / "bad_joints.csv").read_bytes())
            if rows is not None:
                case.meta["expected_rows"] = rows * int(repeat)
        elif what == "option":
            option = data.draw(st.sampled_from(sorted(SIMULATE_OPTIONS)), label="option")
            value, expect = data.draw(st.sampled_from(SIMULATE_OPTIONS[option]), label="value")
            argv = list(base)
            if option == "--joints":
                value = value.replace("$IN", str(d))
                argv = ["simulate", "--out", "s.csv", "--seed", "3"]
            if option == "--setup-seed":
                argv += ["--instrument", "tracker"]
            if option in argv:  # --points, --seed: the fuzzed value replaces the base one
                k = argv.index(option)
                del argv[k:k + 2]
            if option == "--geometric-only":
                argv += [option] + (["--repeat", "2"] if value else [])
            else:
                argv += [option] if value is None else [option, value]
            case.argv, case.expect, case.kind = argv, expect, f"{option} {value}"
            case.meta["names"] = named(option, value)
            case.mutation = f"option {option} {value!r}" if value is not None else f"option {option}"
        else:
            out = broken_out(case, data, root, "s.csv", kinds=FILE_OUT_KINDS + ["sidecar_exists"])
            case.argv = ["simulate", "--out", out, "--points", "random:5", "--seed", "3"]
        execute(case, root, failures)

    run()
    failures.finish()


def _joint_rows(content: bytes):
    """Rows of a --joints file whose q1_rad ... q6_rad all read as finite numbers (the ones measured)."""
    try:
        text = content.decode("utf-8-sig")
        reader = csv.DictReader(io.StringIO(text), delimiter=_delimiter(text))
        reader.fieldnames = [h.strip() for h in reader.fieldnames or []]
        count = 0
        for row in reader:
            try:
                if all(math.isfinite(float((row.get(c) or "").strip())) for c in Q):
                    count += 1
            except (ValueError, AttributeError):
                pass
        return count
    except (UnicodeDecodeError, csv.Error):
        return None


def test_fuzz_identify(inputs):
    failures = Failures("identify", inputs)
    d = inputs["dir"]

    @fuzz_settings(70)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "identify")
        what = data.draw(st.sampled_from(["measurements"] * 5 + ["robot file", "option", "out path"]), label="what")
        case = Case("identify", [], validate=validate_identify, meta={"out": "id"})
        source = data.draw(st.sampled_from(["m.csv", "m.csv", "tracker.csv"]), label="measurements")
        if what == "measurements":
            # not the mutations that leave rows no model fits (radians under _deg, one column shuffled, a 1.5 m
            # outlier): identify then runs IPOPT to its 3000 iterations, 40-70 s on 40 rows, and exits 1 -- more
            # than this file's budget per example (a fault reported by hand, not fuzzed here)
            kinds = [k for k in CSV_KINDS if k not in ("radians_under_deg", "shuffled_column", "outlier_row")]
            write_mutation(root, "bad_m.csv", csv_mutation(data, inputs["text"][source],
                                                           CsvRole("measurements", "identify"), kinds), case)
            case.argv = ["identify", "puma560", "bad_m.csv", "--out", "id"]
            rows = _data_rows((root / "bad_m.csv").read_bytes())
            case.meta["measurement_rows"] = None if rows is None else len(rows)
        elif what == "robot file":
            write_mutation(root, "bad_robot.toml", toml_mutation(data, inputs["text"]["r.toml"], paired=True), case)
            case.argv = ["identify", "bad_robot.toml", str(d / source), "--out", "id"]
        elif what == "option":
            option, value, expect = data.draw(st.sampled_from([
                ("--balance", "-1", "refuse"), ("--balance", "0", "any"), ("--balance", "nan", "refuse"),
                ("--balance", "inf", "refuse"), ("--balance", "abc", "refuse"), ("--balance", "1e308", "any"),
                ("--method", "lm", "refuse"), ("--tool", "sphere", "refuse"), ("--tool", "frame", "any"),
                ("--no-frames", None, "any"), ("--no-hayati", None, "accept"), ("--method", "bfgs", "accept"),
            ]), label="option")
            case.argv = ["identify", "puma560", str(d / source), "--out", "id"] + ([option] if value is None
                                                                                  else [option, value])
            if option in ("--tool", "--no-frames") and value != "point" and source == "tracker.csv":
                expect = "refuse"  # documented: a tool frame's rotation cannot be identified from positions
            case.expect, case.kind, case.mutation = expect, f"{option} {value}", f"option {option} {value!r}"
            case.meta["names"] = named(option, value)
        else:
            case.argv = ["identify", "puma560", str(d / source), "--out", broken_out(case, data, root, "id", True)]
        execute(case, root, failures)

    run()
    failures.finish()


def test_fuzz_fit(inputs):
    failures = Failures("fit", inputs)
    d = inputs["dir"]
    ident = str(inputs["identified"])

    @fuzz_settings(80)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "fit")
        method = data.draw(st.sampled_from(["pisigma", "hybrid"]), label="method")
        what = data.draw(st.sampled_from(["measurements"] * 3 + ["identified", "robot", "option", "out path"]),
                         label="what")
        case = Case("fit", [], validate=validate_fit, meta={"out": "net.json", "identified": ident})
        args = {"--robot": "puma560", "--identified": ident, "--measurements": str(d / "m.csv"), "--out": "net.json",
                "--epochs": EPOCHS}
        if what == "measurements":
            mutation = csv_mutation(data, inputs["text"]["m.csv"], CsvRole("measurements", "fit"))
            write_mutation(root, "bad_m.csv", mutation, case)
            args["--measurements"] = "bad_m.csv"
        elif what == "identified":
            write_mutation(root, "bad_identified.toml", toml_mutation(data, inputs["text"]["identified.toml"],
                                                                      paired=True), case)
            args["--identified"] = case.meta["identified"] = "bad_identified.toml"
        elif what == "robot":
            write_mutation(root, "bad_robot.toml", toml_mutation(data, inputs["text"]["r.toml"], paired=True), case)
            args["--robot"] = "bad_robot.toml"
        elif what == "option":
            option, value, expect = data.draw(st.sampled_from([
                ("--epochs", "0", "refuse"), ("--epochs", "-1", "refuse"), ("--epochs", "x", "refuse"),
                ("--ridge", "-1", "refuse"), ("--ridge", "nan", "refuse"), ("--ridge", "inf", "refuse"),
                ("--training", "lms", "accept"), ("--training", "adam", "refuse"), ("--seed", "-1", "refuse"),
                ("--measurements", str(d / "tracker.csv"), "refuse"), ("--identified", str(d / "r.toml"), "any"),
            ]), label="option")
            args[option] = value
            if option == "--identified":
                case.meta["identified"] = value
            case.expect, case.kind, case.mutation = expect, f"{option} {value}", f"option {option} {value!r}"
            case.meta["names"] = named(option, value)
        else:
            args["--out"] = broken_out(case, data, root, "net.json")
        case.argv = ["fit", method] + [x for kv in args.items() for x in kv]
        execute(case, root, failures)

    run()
    failures.finish()


def test_fuzz_compensate(inputs):
    failures = Failures("compensate", inputs)
    d = inputs["dir"]
    ident = str(inputs["identified"])

    @fuzz_settings(240)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "compensate")
        what = data.draw(st.sampled_from(["targets"] * 4 + ["compensator"] * 2 + ["identified", "robot", "option",
                                                                                 "option", "out path"]), label="what")
        method = data.draw(st.sampled_from(["kinematic", "newton", "optimisation", "hopfield", "pisigma", "hybrid"]),
                           label="method")
        if what == "compensator":
            method = data.draw(st.sampled_from(["pisigma", "hybrid"]), label="learning method")
        targets = data.draw(st.sampled_from(["targets.csv", "targets_q.csv"]), label="targets")
        case = Case("compensate", [], validate=validate_compensate, meta={"out": "c.csv", "target_rows": TARGET_ROWS})
        args = {"--robot": "puma560", "--identified": ident, "--method": method, "--targets": str(d / targets),
                "--out": "c.csv", "--frame": "instrument"}
        if method in ("pisigma", "hybrid"):
            args["--compensator"] = str(d / ("p.json" if method == "pisigma" else "h.json"))
        if what == "targets":
            write_mutation(root, "bad_targets.csv", csv_mutation(data, inputs["text"][targets],
                                                                 CsvRole("targets", "compensate")), case)
            args["--targets"] = "bad_targets.csv"
            rows = _data_rows((root / "bad_targets.csv").read_bytes())
            case.meta["target_rows"] = None if rows is None else len(rows)
        elif what == "compensator":
            write_mutation(root, "bad_net.json", json_mutation(data, inputs["text"]["p.json" if method == "pisigma"
                                                                                    else "h.json"]), case)
            args["--compensator"] = "bad_net.json"
        elif what == "identified":
            write_mutation(root, "bad_identified.toml", toml_mutation(data, inputs["text"]["identified.toml"],
                                                                      paired=True), case)
            args["--identified"] = "bad_identified.toml"
            if method in ("pisigma", "hybrid") and case.expect == "accept":
                case.expect = "refuse"  # the compensator was fitted with the clean file (its SHA-256)
        elif what == "robot":
            write_mutation(root, "bad_robot.toml", toml_mutation(data, inputs["text"]["r.toml"], paired=True), case)
            args["--robot"] = "bad_robot.toml"
        elif what == "option":
            option, value, expect = data.draw(st.sampled_from([
                ("--balance", "-1", "refuse"), ("--balance", "nan", "refuse"), ("--balance", "inf", "refuse"),
                ("--balance", "0", "any"), ("--lambda", "nan", "refuse"), ("--lambda", "-1", "any"),
                ("--lambda", "inf", "refuse"), ("--lambda", "1e308", "any"), ("--iterations", "0", "refuse"),
                ("--iterations", "-2", "refuse"), ("--iterations", "50", "any"), ("--config", "UP-UP", "any"),
                ("--config", "LEFT-BELOW-DOWN", "any"), ("--frame", "tool", "refuse"), ("--frame", None, "any"),
                ("--frame", "base", "any"), ("--compensator", "$IN/p.json", "any"), ("--compensator", None, "any"),
                ("--method", "kalman", "refuse"), ("--targets", "$IN/m.csv", "any"),
                ("--targets", "$IN/r.toml", "refuse"),
                ("--identified", "$IN/r.toml", "any"), ("--robot", "puma560_actual", "any"),
            ]), label="option")
            if value is None:
                args.pop(option, None)
            else:
                args[option] = value.replace("$IN", str(d))
            if option == "--compensator":
                if value is None:
                    expect = "refuse" if method in ("pisigma", "hybrid") else "accept"
                elif method not in ("pisigma", "hybrid"):
                    expect = "refuse"
                elif method == "hybrid":
                    expect = "refuse"  # p.json was fitted for pisigma
                else:
                    expect = "accept"
            if option == "--targets":
                case.meta["target_rows"] = None
            if option == "--lambda" and method != "hopfield":
                expect = "any"  # the Hopfield network's option; other methods ignore it
            if option == "--config" and targets == "targets_q.csv":
                expect = "accept"  # targets with joints: no IK, --config unused
            if option == "--identified" and method in ("pisigma", "hybrid"):
                expect = "refuse"
            case.expect, case.kind, case.mutation = expect, f"{option} {value}", f"option {option} {value!r}"
            case.meta["names"] = named(option, value)
        else:
            args["--out"] = broken_out(case, data, root, "c.csv")
        case.argv = ["compensate"] + [x for kv in args.items() for x in kv]
        execute(case, root, failures)

    run()
    failures.finish()


def test_fuzz_evaluate(inputs):
    failures = Failures("evaluate", inputs)
    d = inputs["dir"]
    ident = str(inputs["identified"])

    @fuzz_settings(150)
    @given(st.data())
    def run(data):
        root = example_dir(inputs, "evaluate")
        what = data.draw(st.sampled_from(["targets"] * 3 + ["measurements"] * 3 + ["identified", "option",
                                                                                   "out path"]), label="what")
        frame = data.draw(st.sampled_from(["instrument", "base"]), label="frame")
        with_out = data.draw(st.booleans(), label="--out")
        case = Case("evaluate", [], validate=validate_evaluate,
                    meta={"out": "ev" if with_out else None, "measurement_rows": 2 * TARGET_ROWS})
        args = {"--robot": "puma560", "--identified": ident, "--targets": str(d / "targets.csv"),
                "--measurements": str(d / "after.csv"), "--frame": frame}
        if with_out:
            args["--out"] = "ev"
        if what == "targets":
            write_mutation(root, "bad_targets.csv", csv_mutation(data, inputs["text"]["targets.csv"],
                                                                 CsvRole("targets", "evaluate")), case)
            args["--targets"] = "bad_targets.csv"
        elif what == "measurements":
            write_mutation(root, "bad_after.csv", csv_mutation(data, inputs["text"]["after.csv"],
                                                               CsvRole("measurements", "evaluate")), case)
            args["--measurements"] = "bad_after.csv"
            rows = _data_rows((root / "bad_after.csv").read_bytes())
            case.meta["measurement_rows"] = None if rows is None else len(rows)
            case.meta["position_only"] = case.kind.startswith("drop_quaternion")
        elif what == "identified":
            write_mutation(root, "bad_identified.toml", toml_mutation(data, inputs["text"]["identified.toml"],
                                                                      paired=True), case)
            args["--identified"] = "bad_identified.toml"
        elif what == "option":
            option, value, expect = data.draw(st.sampled_from([
                ("--identified", None, "refuse" if frame == "base" else "accept"), ("--frame", "tool", "refuse"),
                ("--frame", None, "any"), ("--robot", "puma", "refuse"), ("--targets", "$IN/targets_q.csv", "refuse"),
                ("--measurements", "$IN/m.csv", "refuse"), ("--measurements", "$IN/tracker.csv", "refuse"),
                ("--targets", "$IN/after.csv", "any"), ("--identified", "$IN/r.toml", "any"),
            ]), label="option")
            if value is None:
                args.pop(option, None)
            else:
                args[option] = value.replace("$IN", str(d))
            case.expect, case.kind, case.mutation = expect, f"{option} {value}", f"option {option} {value!r}"
            case.meta["names"] = named(option, value)
        else:
            args["--out"] = broken_out(case, data, root, "ev", is_dir=True)
        case.argv = ["evaluate"] + [x for kv in args.items() for x in kv]
        execute(case, root, failures)

    run()
    failures.finish()


STUDY_CASES = [
    ["reproduce", "--quick", "--out", "plainfile"],
    ["reproduce", "--quick", "--out", "plainfile/sub"],
    ["reproduce", "--quick", "--seed", "x", "--out", "new"],
    ["sweep", "weights", "--quick", "--workers", "1", "--out", "plainfile"],
    ["sweep", "noise", "--quick", "--workers", "1", "--out", "plainfile/sub"],
    ["sweep", "workspace", "--quick", "--workers", "0", "--out", "new"],
    ["sweep", "weights", "--quick", "--workers", "-1", "--out", "plainfile"],
    ["sweep", "nonsense", "--quick", "--out", "new"],
]


def test_fuzz_reproduce_and_sweep_refuse_before_work(inputs):
    """Only refusals (a real run is long): --out an existing file or below one, bad --workers / names."""
    failures = Failures("reproduce / sweep", inputs)

    def one(argv):
        root = example_dir(inputs, argv[0])
        (root / "plainfile").write_text("keep me\n")
        case = Case(argv[0], list(argv), "refuse", " ".join(argv[:1] + argv[-2:]), "bad --out or option")
        execute(case, root, failures)

    run = one
    for argv in STUDY_CASES:  # every case once, explicitly (no generated repeats of a slow command)
        run = example(argv)(run)
    run = settings(fuzz_settings(len(STUDY_CASES)), phases=[Phase.explicit])(given(st.sampled_from(STUDY_CASES))(run))
    run()
    failures.finish()

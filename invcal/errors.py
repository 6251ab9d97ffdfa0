"""The one kind of error a user's input raises, and the command line's exit statuses.

Every exception that means "the input is wrong" (a robot file, a measurement
file, a compensator file, options that do not fit together, data that cannot
determine what was asked) derives from :class:`InputError`. Its message is
one line naming the file and, where there is one, the row, key or column; the
command line prints it as ``invcal: error: <message>`` and exits with
:data:`EXIT_INPUT`, having written nothing.
"""

from __future__ import annotations

#: The command did what was asked.
EXIT_OK = 0
#: A solve failed (identification did not converge or is not identifiable); only its report is written.
EXIT_FAILED = 1
#: Bad input or options: one line on stderr naming file, row/key and column; nothing written.
EXIT_INPUT = 2
#: ``compensate``: some targets were not compensated (their rows keep their status; the count is on stderr).
EXIT_PARTIAL = 3
#: Interrupted (Ctrl-C / SIGINT): nothing half-written (``sweep``: the finished points stay cached).
EXIT_INTERRUPTED = 130

EXIT_STATUSES = {
    EXIT_OK: "success",
    EXIT_FAILED: "a solve failed (identify: not converged or not identifiable; report.md says why, "
                 "identified.toml is not written)",
    EXIT_INPUT: "bad input or options: one line on stderr naming the file, row/key and column; nothing written",
    EXIT_PARTIAL: "compensate: some targets were not compensated; their rows keep the nominal joints and say why "
                  "in status, the count is on stderr",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C): nothing half-written; sweep keeps the points it finished",
}


class InputError(ValueError):
    """Input that cannot be used as given; the message is one line naming file, row/key and column."""

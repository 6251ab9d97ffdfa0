"""Ctrl-C during a CasADi solve: a ``KeyboardInterrupt`` again, not a solver status.

CasADi checks for Ctrl-C between IPOPT iterations (``PyErr_CheckSignals``),
turns the pending ``KeyboardInterrupt`` into its own C++ exception, prints
a warning and returns normally with status ``NonIpopt_Exception_Thrown``,
which would read as a solver failure (and a loop over points would go on to
the next one). :class:`InterruptWatch` puts that right for every IPOPT solve
of the package: the identification's and the per-point compensator's.
"""

from __future__ import annotations

import io
import signal
import sys
import threading

#: What CasADi's warning says when a Ctrl-C stopped its solve.
CASADI_INTERRUPT = "KeyboardInterruptException"


class InterruptWatch:
    """A context for CasADi solves after which a Ctrl-C raises ``KeyboardInterrupt``.

    In the main thread (the only one that receives signals) it records the
    SIGINT with its own handler (which still raises, so CasADi still stops
    the solver), holds what the solves print to ``sys.stderr`` and, at the
    end, raises ``KeyboardInterrupt`` if a Ctrl-C came. Where another SIGINT
    handler is installed it leaves it alone and recognises the interrupt by
    CasADi's warning (:data:`CASADI_INTERRUPT`) instead. In other threads it
    does nothing.

    What the solves printed is written to the real ``sys.stderr`` at the end
    when no Ctrl-C came. After a Ctrl-C it is dropped: it is the interrupt's
    echo (CasADi's warning, and the tracebacks of Python callbacks that
    ``on_interrupt`` made fail, which CasADi prints as IPOPT steps back from
    them), unless ``earlier_failure`` reports an exception other than a
    ``KeyboardInterrupt``, a genuine error the output explains: then it is
    written.

    Parameters
    ----------
    on_interrupt : callable, optional
        Called at the SIGINT, before the ``KeyboardInterrupt`` (the batched
        identification's objective then fails every later evaluation, so the
        solve stops even when the interrupt lands in its callbacks).
    earlier_failure : callable, optional
        Returns the first exception the solve's callbacks raised, or ``None``.

    Attributes
    ----------
    interrupted : bool
        Whether a Ctrl-C has been seen (see :meth:`stopped` within the block).
    """

    def __init__(self, on_interrupt=None, earlier_failure=None):
        self.on_interrupt = on_interrupt
        self.earlier_failure = earlier_failure

    def __enter__(self):
        self.interrupted = False
        self.active = threading.current_thread() is threading.main_thread()
        self.handler = None
        if self.active:
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                self.handler = signal.signal(signal.SIGINT, self._on_sigint)
            self.stderr, self.buffer = sys.stderr, io.StringIO()
            sys.stderr = self.buffer
        return self

    def stopped(self) -> bool:
        """Whether a Ctrl-C has stopped a solve so far: for a loop of solves to leave at once."""
        if self.active and not self.interrupted and CASADI_INTERRUPT in self.buffer.getvalue():
            self.interrupted = True
        return self.interrupted

    def _on_sigint(self, signum, frame):
        self.interrupted = True
        if self.on_interrupt is not None:
            self.on_interrupt()
        raise KeyboardInterrupt

    def __exit__(self, exc_type, exc, tb):
        if not self.active:
            return False
        try:
            sys.stderr = self.stderr  # first: a second Ctrl-C from here on still finds the real stderr
        finally:
            if self.handler is not None:
                signal.signal(signal.SIGINT, self.handler)
        text = self.buffer.getvalue()
        if CASADI_INTERRUPT in text:
            self.interrupted = True
        failure = None if self.earlier_failure is None else self.earlier_failure()
        genuine = failure is not None and not isinstance(failure, KeyboardInterrupt)
        if text and (genuine or not self.interrupted):
            sys.stderr.write(text)
        if self.interrupted:
            if exc_type is None:
                raise KeyboardInterrupt
            if not issubclass(exc_type, KeyboardInterrupt):  # what the interrupt made fail: still a Ctrl-C
                raise KeyboardInterrupt from exc
        return False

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

    In the main thread (the only one that receives signals) it puts its own
    SIGINT handler in front of the one installed: Python's default, or any
    other Python handler, which it calls. When that raises (Python's default
    always does), the watch records the interrupt and lets the exception
    through, so CasADi still stops the solver, and raises ``KeyboardInterrupt``
    at the end. A handler that does not raise has handled the signal its own
    way: no interrupt is recorded. Where SIGINT is ignored or at the system's
    default, nothing is installed, and CasADi's warning
    (:data:`CASADI_INTERRUPT`) is the only sign. In other threads it does
    nothing.

    It holds what the solves print to ``sys.stderr`` until the end. With no
    Ctrl-C it is all written then. After a Ctrl-C it is dropped as the
    interrupt's echo (CasADi's warning, and the tracebacks of Python callbacks
    that ``on_interrupt`` made fail, which CasADi prints as IPOPT steps back
    from them; around a loop of solves, what earlier solves printed goes with
    it), unless ``earlier_failure`` reports an exception other than a
    ``KeyboardInterrupt``, a genuine error the output explains: then it is
    written.

    Parameters
    ----------
    on_interrupt : callable, optional
        Called at the SIGINT, before the ``KeyboardInterrupt`` goes on (the
        batched identification's objective then fails every later evaluation,
        so the solve stops even when the interrupt lands in its callbacks).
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
        self.previous = None  # the handler the watch stands in front of (None: it installed nothing)
        if not self.active:
            return self
        self.stderr, self.buffer = sys.stderr, io.StringIO()
        try:
            previous = signal.getsignal(signal.SIGINT)
            if callable(previous):
                signal.signal(signal.SIGINT, self._on_sigint)
                self.previous = previous
            sys.stderr = self.buffer
        except BaseException:  # a Ctrl-C right here: nothing of the watch's left behind
            self._restore()
            raise
        return self

    def stopped(self) -> bool:
        """Whether a Ctrl-C has stopped a solve so far: for a loop of solves to leave at once."""
        if self.active and not self.interrupted:
            self.interrupted = CASADI_INTERRUPT in self.buffer.getvalue()  # the sign where it installed nothing
        return self.interrupted

    def _on_sigint(self, signum, frame):
        if self.interrupted:  # a second Ctrl-C: the real stderr back now, in case it lands in __exit__
            sys.stderr = self.stderr
        try:
            self.previous(signum, frame)
        except BaseException:
            self.interrupted = True
            if self.on_interrupt is not None:
                self.on_interrupt()
            raise

    def _restore(self):
        try:
            sys.stderr = self.stderr
        finally:
            if self.previous is not None:
                signal.signal(signal.SIGINT, self.previous)

    def __exit__(self, exc_type, exc, tb):
        if not self.active:
            return False
        self._restore()  # stderr first: a Ctrl-C from here on still finds the real one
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

"""Ctrl-C around CasADi solves (:mod:`invcal.interrupts`): a ``KeyboardInterrupt``, the echo dropped.

Tests marked ``default_handler`` need Python's default SIGINT handler (they
skip under another); the tests of other handlers install their own and put
the process's back.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

import pytest
from conftest import area_targets

from invcal.compensate.optimisation import IpoptOptimisation
from invcal.interrupts import CASADI_INTERRUPT, InterruptWatch
from invcal.model.puma560 import puma560_actual

default_handler = pytest.mark.skipif(signal.getsignal(signal.SIGINT) is not signal.default_int_handler,
                                     reason="another SIGINT handler is installed: the watch leaves it alone")


@default_handler
def test_without_a_ctrl_c_what_the_solve_printed_is_written(capsys):
    with InterruptWatch() as watch:
        print("a solver's warning", file=sys.stderr)
        assert not watch.stopped()
    assert capsys.readouterr().err == "a solver's warning\n"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@default_handler
def test_a_ctrl_c_calls_the_hook_raises_and_drops_the_echo(capsys):
    calls = []
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch(lambda: calls.append("interrupted")):
            print("an evaluation failed after the interrupt", file=sys.stderr)
            signal.raise_signal(signal.SIGINT)
    assert calls == ["interrupted"]
    assert capsys.readouterr().err == ""
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler and sys.stderr is not None


@default_handler
def test_a_ctrl_c_whose_exception_was_lost_is_raised_at_the_end(capsys):
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch() as watch:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass  # swallowed, as in glue code between callbacks
            assert watch.stopped()
            print("echo", file=sys.stderr)
    assert capsys.readouterr().err == ""


@default_handler
def test_a_second_ctrl_c_puts_the_real_stderr_back_at_once():
    """So that a second interrupt landing as the block ends still leaves the CLI's one line a real stderr."""
    real = sys.stderr
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch():
            for _ in range(2):
                try:
                    signal.raise_signal(signal.SIGINT)
                except KeyboardInterrupt:
                    pass
            assert sys.stderr is real
    assert sys.stderr is real


@default_handler
def test_a_genuine_error_before_the_ctrl_c_keeps_what_was_printed(capsys):
    failure = ValueError("a bad measurement row")
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch(earlier_failure=lambda: failure):
            print("Traceback ... ValueError: a bad measurement row", file=sys.stderr)
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass
    assert "ValueError: a bad measurement row" in capsys.readouterr().err


@default_handler
def test_what_an_interrupt_made_fail_is_still_a_ctrl_c():
    with pytest.raises(KeyboardInterrupt) as info:
        with InterruptWatch():
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass
            raise RuntimeError("an earlier evaluation raised KeyboardInterrupt")
    assert isinstance(info.value.__cause__, RuntimeError)


@pytest.fixture
def sigint_handler():
    """Install a SIGINT handler for the test (the process's own put back after it)."""
    before = signal.getsignal(signal.SIGINT)
    yield lambda handler: signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGINT, before)


def test_another_handler_that_raises_is_called_and_the_interrupt_recorded(sigint_handler, capsys):
    calls = []

    def own(signum, frame):
        calls.append(signum)
        raise KeyboardInterrupt

    sigint_handler(own)
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch(lambda: calls.append("hook")) as watch:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass
            assert watch.stopped()
            print("echo", file=sys.stderr)
    assert calls == [signal.SIGINT, "hook"] and capsys.readouterr().err == ""
    assert signal.getsignal(signal.SIGINT) is own  # put back


def test_another_handler_that_does_not_raise_has_handled_it(sigint_handler, capsys):
    """A handler of the application's own that only takes note: no interrupt, the output written."""
    calls = []
    sigint_handler(lambda signum, frame: calls.append(signum))
    with InterruptWatch(lambda: calls.append("hook")) as watch:
        signal.raise_signal(signal.SIGINT)
        print("a solver's warning", file=sys.stderr)
        assert not watch.stopped()
    assert calls == [signal.SIGINT] and capsys.readouterr().err == "a solver's warning\n"


def test_with_sigint_ignored_casadis_warning_is_the_sign(sigint_handler, capsys):
    sigint_handler(signal.SIG_IGN)
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch() as watch:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # nothing installed
            assert not watch.stopped()
            print(f'CasADi - WARNING("{CASADI_INTERRUPT}")', file=sys.stderr)
            assert watch.stopped()
    assert capsys.readouterr().err == ""
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_off_the_main_thread_it_does_nothing(capsys):
    seen = []

    def work():
        with InterruptWatch() as watch:
            print("from a worker", file=sys.stderr)
            seen.append(watch.stopped())

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert seen == [False] and "from a worker" in capsys.readouterr().err


@default_handler
def test_a_ctrl_c_stops_the_per_point_ipopt_compensator():
    """A SIGINT 0.5 s into a loop of per-point IPOPT solves (1-2 ms each here: the 4000 poses would take
    several seconds): it ends in a ``KeyboardInterrupt``. Before the watch, CasADi turned it into
    one point's ``ipopt:NonIpopt_Exception_Thrown`` and the loop went on to the end."""
    robot = puma560_actual()
    T, q0 = area_targets(robot, 4000, seed=11)
    engine = IpoptOptimisation(robot)
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            engine.compensate(T, q0 + 0.01)
    finally:
        timer.cancel()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

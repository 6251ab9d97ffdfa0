"""Ctrl-C around CasADi solves (:mod:`invcal.interrupts`): a ``KeyboardInterrupt``, the echo dropped.

The watch changes the process's SIGINT handler only where it is Python's
default; under another handler these tests skip (the watch then leaves it
alone, and only CasADi's warning tells it of an interrupt: tested too).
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


def test_casadis_warning_is_recognised_under_any_handler(monkeypatch, capsys):
    """With a handler of the caller's own the watch installs nothing: CasADi's warning is the sign."""
    monkeypatch.setattr(signal, "getsignal", lambda signum: (lambda *a: None))  # as if another were set
    with pytest.raises(KeyboardInterrupt):
        with InterruptWatch() as watch:
            assert not watch.stopped()
            print(f'CasADi - WARNING("{CASADI_INTERRUPT}")', file=sys.stderr)
            assert watch.stopped()
    assert capsys.readouterr().err == ""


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
    """A SIGINT 0.5 s into a loop of per-point IPOPT solves (about 5 ms each here, so thousands of poses
    would take many seconds): it ends in a ``KeyboardInterrupt``. Before the watch, CasADi turned it into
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

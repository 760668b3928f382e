"""baselines.forked.ForkedCall: a function in a forked child, its result or its failure back in the parent."""

import os

import pytest

from baselines.forked import ForkedCall


def _pid_and(x):
    return os.getpid(), x * 2


def _raise():
    raise ValueError("no plot today")


def _die():
    os._exit(3)


def test_the_result_comes_from_another_process():
    pid, value = ForkedCall(_pid_and, 21).result()
    assert value == 42 and pid != os.getpid()


def test_an_exception_in_the_child_is_named_in_the_parent():
    with pytest.raises(RuntimeError, match="the plotter failed: ValueError: no plot today"):
        ForkedCall(_raise, what="the plotter").result()


def test_a_child_that_dies_gives_its_exit_status_and_stop_is_idempotent():
    call = ForkedCall(_die)
    with pytest.raises(RuntimeError, match="ended \\(exit status 3\\)"):
        call.result(poll=0.05)
    call.stop()
    call.stop()


def _unpicklable():
    return lambda: 1


def test_a_result_that_cannot_be_pickled_is_named():
    with pytest.raises(RuntimeError, match="failed: .*(Pickl|pickl)"):
        ForkedCall(_unpicklable).result()

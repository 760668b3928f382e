"""baselines.lifeline: stop signals as Ctrl-C, and an interrupt that lands in a finalizer."""

import os
import signal
import sys
import time

from baselines.lifeline import stop_signals_interrupt


class _SignalsInDel:
    """Sends itself a signal from its finalizer: the handler's KeyboardInterrupt is then raised inside
    ``__del__``, where Python can only report it as unraisable (as inside SQLAlchemy's weakref callbacks)."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGUSR1)
        time.sleep(0.05)


class _RaisesInDel:
    def __del__(self):
        raise ValueError("from a finalizer")


def test_an_interrupt_inside_a_finalizer_is_recorded_and_not_reported(monkeypatch):
    """The stop is recorded for the caller; the interrupt's unraisable report (Python's "Exception
    ignored ... Traceback" on stderr) is dropped; any other unraisable error still reaches the hook."""
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda info: seen.append(type(info.exc_value)))
    with stop_signals_interrupt((signal.SIGUSR1,)) as stopped:
        obj = _SignalsInDel()
        del obj
        other = _RaisesInDel()
        del other
    assert stopped == [signal.SIGUSR1]
    assert seen == [ValueError]
    assert sys.unraisablehook is not None and sys.unraisablehook.__name__ == "<lambda>"  # put back


def test_the_hook_is_put_back_with_no_signals_named():
    hook = sys.unraisablehook
    with stop_signals_interrupt(()):
        assert sys.unraisablehook is not hook
    assert sys.unraisablehook is hook

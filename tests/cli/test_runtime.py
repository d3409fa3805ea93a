"""The command line's signal handling: an interruption that a finaliser dropped is not lost."""

import os
import signal
import time

import pytest

from salientvo.cli.runtime import Terminated, interruptions_raise, interruptions_recorded


def _deliver(signum: int) -> None:
    os.kill(os.getpid(), signum)
    time.sleep(0.05)  # the handler runs at the next bytecode of the main thread


@pytest.mark.parametrize(
    ("signum", "error"), [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)]
)
def test_a_signal_whose_exception_was_dropped_is_raised_again(signum, error):
    before = signal.getsignal(signum)
    with interruptions_raise() as signals:
        signals.raise_if_received()  # nothing received yet: nothing raised
        with pytest.raises(error):
            _deliver(signum)
        # as when the exception is raised inside a __del__: printed, dropped
        assert signals.signum == signum
        with pytest.raises(error):
            signals.raise_if_received()
    assert signal.getsignal(signum) is before


def test_sigint_is_not_taken_for_sigterm():
    with interruptions_raise() as signals:
        with pytest.raises(KeyboardInterrupt) as caught:
            _deliver(signal.SIGINT)
        assert not isinstance(caught.value, Terminated)
        with pytest.raises(KeyboardInterrupt) as again:
            signals.raise_if_received()
        assert not isinstance(again.value, Terminated)


@pytest.mark.parametrize(
    ("signum", "error"), [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)]
)
def test_a_recorded_signal_waits_for_the_loop_and_a_second_one_raises(signum, error):
    before = signal.getsignal(signum)
    with interruptions_recorded() as signals:
        _deliver(signum)  # recorded, not raised: the loop stops at its next step
        assert signals.signum == signum
        with pytest.raises(error):
            _deliver(signum)
    assert signal.getsignal(signum) is before

"""Background work (uavjax/training/background.py): the value or the error reaches the caller, the caller is not held."""

from __future__ import annotations

import threading

import pytest

from uavjax.training.background import Background


def test_the_value_comes_back_and_the_work_runs_on_its_own_daemon_thread():
    started, release = threading.Event(), threading.Event()

    def work():
        started.set()
        release.wait(5)
        return threading.current_thread()

    later = Background(work, "probe")
    assert started.wait(5)  # running before result() is asked for
    release.set()
    thread = later.result()
    assert thread is not threading.current_thread() and thread.daemon and thread.name == "probe"
    assert later.seconds is not None


def test_the_error_is_raised_in_the_caller():
    def work():
        raise ValueError("refine.episodes must be positive")

    with pytest.raises(ValueError, match="refine.episodes"):
        Background(work).result()

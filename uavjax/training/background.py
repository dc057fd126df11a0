"""Work started on a daemon thread now and collected later: the next phase's programs compile while this one runs.

    later = Background(lambda: compile_refinement(env, config, actor_shape))   # returns at once
    ...                                                                        # TD3 trains meanwhile
    programs = later.result()                                                  # waits, re-raises its error

XLA compiles with the GIL released, and a CPU run leaves one of two cores mostly idle (the cold
default run used 129% of one core), so a compile in the background costs the foreground little. A
daemon thread never holds up an interrupted run's exit.
"""

from __future__ import annotations

import threading
import time
from typing import Callable


class Background:
    """One call of work on a daemon thread; result() waits for it and returns its value or raises its error."""

    def __init__(self, work: Callable[[], object], name: str = "uavjax-background"):
        self._value, self._error, self.seconds = None, None, None
        self._thread = threading.Thread(target=self._run, args=(work,), name=name, daemon=True)
        self._thread.start()

    def _run(self, work: Callable[[], object]) -> None:
        start = time.perf_counter()
        try:
            self._value = work()
        except BaseException as error:  # handed to the caller of result()
            self._error = error
        self.seconds = time.perf_counter() - start

    def result(self):
        """The work's value, once done (its exception is raised here, in the caller's thread)."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value

"""Ctrl-C as a terminal sends it (SIGINT to the whole process group): the first one ends the run
as ``interrupted``, so that what ran is still written (the bag closed, the metrics and figures of
what ran); a second one aborts, after saying what it abandons (docs/ros.md, "Ctrl-C").

The recorder's bag writer process ignores SIGINT (:mod:`.bag_writer`): the recorder closes
it, or, if the recorder is gone, the end of its input does.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def first_ctrl_c(stop: Callable[[], None], abandons: str,
                 doing: str = "stopping, keeping what ran") -> Iterator[None]:
    """Within the block, the first SIGINT calls ``stop()`` (which must only ask the run to end:
    it runs in the signal handler, between two Python bytecodes) and says so on stderr; the
    second raises KeyboardInterrupt after saying it abandons ``abandons``. ``doing``: what the
    first one does, as the message says it. Outside the main
    thread (where Python delivers no signal) the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    count = 0

    def handler(signum, frame):
        nonlocal count
        count += 1
        if count == 1:
            print(f"aerial-ftc: Ctrl-C: {doing} (Ctrl-C again abandons {abandons})",
                  file=sys.stderr, flush=True)
            stop()
            return
        print(f"aerial-ftc: second Ctrl-C: abandoning {abandons}", file=sys.stderr, flush=True)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)

"""The bound on a process's teardown: past a limit, every thread's stack to the log, then the end.

rclpy's and DDS's teardown has hung now and then (``destroy_node``, ``destroy_subscription``: docs/design.md,
"Shutdown"), so every process of a flight bounds it.  The stacks come from faulthandler's own thread, which
needs no GIL, so they are written even when the teardown holds it in native code.  How the process then ends
says whether its work was done:

- **an error** (``end="error"``): faulthandler exits 1, as a crash does;
- **forced** (``end="forced"``): the work was done (the simulator ended its flight, a recorder closed its
  bag) and only the teardown passed its limit.  The kernel ends the process with SIGALRM, an alarm armed
  with the watch (:data:`FORCED_STACKS_LEAD_S` after the stacks), which no held GIL can delay either; its
  parent sees :data:`FORCED_EXIT_CODE`.  A simulator whose teardown passed its limit after its flight
  exited 1, and ``fly`` counted the flight as not complete (a clean-clone run, 2026-12-24).
"""

from __future__ import annotations

import contextlib
import faulthandler
import io
import signal
import sys
from typing import Optional

#: the first line faulthandler writes when a watch fires
TIMEOUT_MARK = "Timeout ("
#: the signal that ends a process whose teardown was forced ...
FORCED_SIGNAL = signal.SIGALRM
#: ... and its exit code as its parent sees it (``Popen.returncode``: minus the signal)
FORCED_EXIT_CODE = -int(FORCED_SIGNAL)
#: the alarm comes this long after the stacks, which faulthandler writes at the limit [s]
FORCED_STACKS_LEAD_S = 0.5
ENDS = (None, "error", "forced")


def fault_stream():
    """The stream faulthandler can write to: ``sys.stderr`` where it is a file, else the process's own
    stderr (pytest's ``capsys`` and a caller's ``StringIO`` have no file descriptor, and faulthandler
    raised ``io.UnsupportedOperation`` on them: CI, 2026-12-21), else none."""
    for stream in (sys.stderr, sys.__stderr__):
        try:
            if stream is not None and stream.fileno() >= 0:
                return stream
        except (AttributeError, ValueError, OSError, io.UnsupportedOperation):
            continue
    return None


#: the watch armed an alarm (disarm cancels only its own)
_alarm = False


def arm(seconds: float, end: Optional[str]) -> bool:
    """Past ``seconds``, every thread's stack to stderr, then ``end`` (None: the process goes on; ``"error"``:
    exit 1; ``"forced"``: :data:`FORCED_EXIT_CODE`, or exit 1 where SIGALRM has a handler, such as
    pytest-timeout's, which the watch leaves alone).  Returns False,
    and arms nothing, where no stream has a file descriptor: the watch must never stop what it watches."""
    if end not in ENDS:
        raise ValueError(f"end={end!r}: expected one of {ENDS}")
    stream = fault_stream()
    if stream is None:
        return False
    global _alarm
    _alarm = end == "forced" and signal.getsignal(FORCED_SIGNAL) == signal.SIG_DFL
    faulthandler.dump_traceback_later(seconds, exit=end is not None and not _alarm, file=stream)
    if _alarm:
        signal.setitimer(signal.ITIMER_REAL, seconds + FORCED_STACKS_LEAD_S)
    return True


def disarm() -> None:
    """The teardown came back in time: no stacks, no end."""
    global _alarm
    if _alarm:
        signal.setitimer(signal.ITIMER_REAL, 0)
        _alarm = False
    faulthandler.cancel_dump_traceback_later()


@contextlib.contextmanager
def bounded(seconds: float, end: Optional[str]):
    """:func:`arm` for the body, :func:`disarm` after it (the body's own error is the one raised)."""
    armed = arm(seconds, end)
    try:
        yield
    finally:
        if armed:
            disarm()

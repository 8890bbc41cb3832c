"""The teardown watch (formation_ros.teardown): how a process whose teardown passes its limit ends, in real
processes (faulthandler's thread and the kernel's alarm)."""

from __future__ import annotations

import io
import subprocess
import sys
import textwrap

import pytest

from formation_ros import teardown

PROGRAM = textwrap.dedent("""
    import signal, sys, time
    from formation_ros import teardown
    if sys.argv[3] == "handled":  # a handler of SIGALRM that is not the watch's (pytest-timeout's)
        signal.signal(signal.SIGALRM, lambda *_: None)
    def stuck_in_teardown(seconds):
        time.sleep(seconds)
    with teardown.bounded(0.3, None if sys.argv[1] == "none" else sys.argv[1]):
        stuck_in_teardown(float(sys.argv[2]))
    print("after the teardown")
""")


def run(end: str, sleep_s: float, handler: str = "default") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PROGRAM, end, str(sleep_s), handler],
                          capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("end, code", [("forced", teardown.FORCED_EXIT_CODE), ("error", 1)])
def test_a_teardown_past_its_limit_writes_its_stacks_then_ends_with_the_code_of_its_kind(end, code):
    done = run(end, 20)
    assert done.returncode == code, done
    assert done.stderr.startswith(teardown.TIMEOUT_MARK) and "stuck_in_teardown" in done.stderr
    assert "after the teardown" not in done.stdout


def test_a_teardown_in_time_leaves_no_stacks_and_no_alarm():
    done = run("forced", 0.05)
    assert done.returncode == 0 and done.stdout == "after the teardown\n" and done.stderr == ""


def test_a_watch_without_an_end_only_writes_the_stacks():
    done = run("none", 0.8)
    assert done.returncode == 0 and "after the teardown" in done.stdout and "stuck_in_teardown" in done.stderr


def test_where_sigalrm_has_a_handler_a_forced_end_leaves_it_alone_and_exits_1():
    done = run("forced", 20, handler="handled")
    assert done.returncode == 1 and "stuck_in_teardown" in done.stderr, done


def test_an_unknown_end_is_refused_with_the_allowed_ones():
    with pytest.raises(ValueError, match=r"end='crash': expected one of \(None, 'error', 'forced'\)"):
        teardown.arm(1.0, "crash")


def test_the_teardown_watch_arms_where_stderr_is_no_file_and_the_body_always_runs(monkeypatch):
    """pytest's capsys (a StringIO) has no file descriptor: faulthandler raised on it and the topic and graph
    commands then skipped their rclpy teardown, leaving their participants on the graph (CI, 2026-12-21)."""
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    ran = []
    with teardown.bounded(30.0, None):
        ran.append("body")
    assert ran == ["body"]
    with pytest.raises(ZeroDivisionError):  # the watch is cancelled and the body's error is the one raised
        with teardown.bounded(30.0, None):
            raise ZeroDivisionError("in the body")


WATCHED = textwrap.dedent("""
    import io, sys, time
    from formation_ros import teardown
    sys.stderr = io.StringIO()  # as under capsys
    def stuck_in_teardown():
        time.sleep(30)
    with teardown.bounded(0.5, "error"):
        stuck_in_teardown()
""")


def test_a_teardown_past_its_watch_prints_its_stacks_on_the_process_stderr_and_exits():
    done = subprocess.run([sys.executable, "-c", WATCHED], capture_output=True, text=True, timeout=20)
    assert done.returncode == 1
    assert "most recent call first" in done.stderr and "stuck_in_teardown" in done.stderr

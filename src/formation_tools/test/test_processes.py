"""The launcher's process handling: a process that ignores SIGINT and SIGTERM is killed, and tells where it hung."""

import sys
import textwrap
import time

import pytest

from formation_tools.processes import RosProcess

pytestmark = pytest.mark.unit

HUNG = textwrap.dedent("""
    import faulthandler, signal, sys, time
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    print("ready", flush=True)
    def stuck_in_teardown():
        while True:
            time.sleep(0.05)
    stuck_in_teardown()
""")


def wait_for_ready(proc: RosProcess) -> None:
    deadline = time.monotonic() + 20
    while "ready" not in proc.log_text():
        assert time.monotonic() < deadline, proc.log_text()
        time.sleep(0.05)


def test_a_process_deaf_to_sigint_and_sigterm_is_killed_after_printing_its_stack(tmp_path):
    proc = RosProcess([sys.executable, "-c", HUNG], tmp_path / "hung.log", stack_dump_on_kill=True).start()
    wait_for_ready(proc)
    assert proc.stop(sigint_timeout_s=0.5, sigterm_timeout_s=0.5, sigkill_timeout_s=5.0) == -9
    log = (tmp_path / "hung.log").read_text()
    assert "most recent call first" in log and "stuck_in_teardown" in log


def test_without_stack_dumps_the_process_is_killed_all_the_same(tmp_path):
    proc = RosProcess([sys.executable, "-c", HUNG], tmp_path / "hung.log").start()
    wait_for_ready(proc)
    assert proc.stop(sigint_timeout_s=0.5, sigterm_timeout_s=0.5, sigkill_timeout_s=5.0) == -9
    assert "stuck_in_teardown" not in (tmp_path / "hung.log").read_text()


def test_ctrl_c_while_installed_only_sets_a_flag_and_check_raises_it_where_the_program_asks():
    import os
    import signal

    from formation_tools.processes import CtrlC

    def before(_signum, _frame):
        raise AssertionError("the handler before it ran while CtrlC was installed")

    old = signal.signal(signal.SIGINT, before)
    try:
        ctrl_c = CtrlC().install()
        ctrl_c.check()  # not pressed: nothing
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs in the main thread between bytecodes: no exception here
        assert ctrl_c.pressed
        with pytest.raises(KeyboardInterrupt):
            ctrl_c.check()
        ctrl_c.restore()
        assert signal.getsignal(signal.SIGINT) is before
        ctrl_c.restore()  # twice: still the one before
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        signal.signal(signal.SIGINT, old)

"""Real ROS node processes: start, log, watch, stop (SIGINT, then SIGTERM, then SIGKILL).

Used by ``scripts/formation fly`` and by the system tests (the launch_testing pattern, written
with pytest).

Every process inherits ``os.environ`` (ROS_DOMAIN_ID, and the LD_LIBRARY_PATH /
_ROS_WHEELS_BOOTSTRAP_COMPLETE pair set by scripts/env.sh). Output goes to a log file; nothing
is read from pipes, so a chatty node can never block.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

#: True where the command run is the process itself (``python -m formation_tools.cli``, what
#: ``scripts/formation`` runs); False where a caller runs it in its own process (a test calling ``cli.main``)
COMMAND_IS_PROCESS = False


class CtrlC:
    """While installed, Ctrl-C (SIGINT) only sets a flag, and :meth:`check` raises ``KeyboardInterrupt``
    where the program calls it, between spins.  Python's default handler raises it wherever the program
    is, and inside rclpy's take of a message pybind11 turned it into a ``RuntimeError`` ("Unable to convert
    call argument"), which ended ``fly`` with a traceback and without its results (CI, 2026-12-18).

    Installed only from the main thread (the only one that may set handlers); :meth:`restore` puts the
    handler before it back, or, where that was not Python's, Python's own (``KeyboardInterrupt``)."""

    def __init__(self) -> None:
        self.pressed = False
        self._installed = False
        self._previous = None

    def install(self) -> "CtrlC":
        if not self._installed and threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._press)
            self._installed = True
        return self

    def _press(self, _signum, _frame) -> None:
        self.pressed = True

    def check(self) -> None:
        """``KeyboardInterrupt`` once Ctrl-C was pressed."""
        if self.pressed:
            raise KeyboardInterrupt

    def restore(self) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous if self._previous is not None else signal.default_int_handler)
            self._installed = False


class RosProcessError(RuntimeError):
    """A node process died or did not become ready in time."""


def find_executable(package: str, name: str) -> Path:
    """Path of ``<prefix>/lib/<package>/<name>`` on AMENT_PREFIX_PATH (what ``ros2 run`` runs)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        candidate = Path(prefix) / "lib" / package / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise FileNotFoundError(
        f"executable '{name}' of package '{package}' not found under lib/{package}/ of any "
        f"AMENT_PREFIX_PATH entry ({len(prefixes)} searched); was the workspace built and "
        "install/setup.bash sourced (scripts/test does both)?"
    )


def formation_script() -> Path:
    """``scripts/formation`` of the checkout this package runs from (the tools that fly flights
    one after another call it as a user would)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "scripts" / "formation").is_file():
            return parent / "scripts" / "formation"
    return Path("scripts/formation")


class RosProcess:
    """One node process, its log file, and a stop() that escalates SIGINT, SIGTERM, SIGKILL.

    Parameters
    ----------
    argv
        Command line, e.g. ``[find_executable("pkg", "node"), "--ros-args", "-p", "x:=1"]``
        or ``[sys.executable, "-m", "pkg.node"]``.
    log_path
        File receiving the process's stdout and stderr, interleaved.
    env
        Extra environment variables, layered over ``os.environ`` (never a replacement for it:
        the ROS wheels need LD_LIBRARY_PATH and the bootstrap guard passed on together).
    """

    def __init__(self, argv: Sequence[str | os.PathLike], log_path: Path,
                 env: dict[str, str] | None = None, stack_dump_on_kill: bool = False) -> None:
        """``stack_dump_on_kill``: the process is a formation node (``run_node``), which prints its
        Python stacks on SIGUSR1; :meth:`stop` asks for them before a SIGKILL."""
        self.stack_dump_on_kill = stack_dump_on_kill
        self.argv = [str(a) for a in argv]
        self.log_path = Path(log_path)
        self.env = {**os.environ, **(env or {})}
        self.popen: subprocess.Popen | None = None
        self.returncode: int | None = None
        self._interrupted = False
        self._interrupted_at: float | None = None
        #: seconds from the first SIGINT to the exit, as far as :meth:`poll_exit` saw it
        self.exit_after_s: float | None = None
        self._log_file = None

    @property
    def name(self) -> str:
        return Path(self.argv[0]).name if self.argv[0] != sys.executable else " ".join(self.argv[1:3])

    def start(self) -> "RosProcess":
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log_file = open(self.log_path, "wb")
        argv = self.argv
        setpriv = shutil.which("setpriv")
        if setpriv:
            # If pytest itself dies (SIGKILL, OOM), the node dies with it instead of lingering
            # on a domain id that the next run may take. setpriv execs: same pid, same signals.
            argv = [setpriv, "--pdeathsig", "KILL", "--", *argv]
        self.popen = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            env=self.env,
            start_new_session=True,  # a Ctrl-C at the terminal reaches pytest only
        )
        return self

    @property
    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def log_text(self) -> str:
        if self._log_file is not None and not self._log_file.closed:
            self._log_file.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def log_tail(self, lines: int = 30) -> str:
        return "\n".join(self.log_text().splitlines()[-lines:])

    def check_alive(self) -> None:
        """Raise RosProcessError, with the log tail, if the process has exited."""
        if self.popen is not None and self.popen.poll() is not None:
            raise RosProcessError(
                f"{self.name} exited early with code {self.popen.returncode}; "
                f"log {self.log_path}:\n{self.log_tail()}"
            )

    def wait(self, timeout_s: float) -> int:
        """Wait for the process to exit on its own; return its exit code."""
        assert self.popen is not None, "start() first"
        try:
            self.returncode = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise RosProcessError(
                f"{self.name} still running after {timeout_s} s; log {self.log_path}:\n"
                f"{self.log_tail()}"
            ) from None
        self._close_log()
        return self.returncode

    def interrupt(self) -> None:
        """Send SIGINT now without waiting (to stop many processes at once); stop() then waits for it."""
        if self.popen is not None and self.popen.poll() is None and not self._interrupted:
            try:
                self.popen.send_signal(signal.SIGINT)
                self._interrupted = True
                self._interrupted_at = time.monotonic()
            except ProcessLookupError:
                pass

    def poll_exit(self) -> bool:
        """True once the process has exited; the first time, notes how long after :meth:`interrupt`."""
        if self.popen is None or self.popen.poll() is None:
            return False
        if self.exit_after_s is None and self._interrupted_at is not None:
            self.exit_after_s = time.monotonic() - self._interrupted_at
        return True

    def stop(self, sigint_timeout_s: float = 10.0, sigterm_timeout_s: float = 5.0,
             sigkill_timeout_s: float = 5.0) -> int:
        """Stop the process: SIGINT (once), then SIGTERM, then SIGKILL, each after a timeout.

        Returns the exit code (negative signal number if a signal killed it, as in Popen).
        Calling it again returns the same code.
        """
        if self.popen is None:
            raise RosProcessError("stop() before start()")
        if self.returncode is not None:
            return self.returncode
        for sig, timeout_s in ((signal.SIGINT, sigint_timeout_s),
                               (signal.SIGTERM, sigterm_timeout_s),
                               (signal.SIGKILL, sigkill_timeout_s)):
            if self.popen.poll() is not None:
                break
            if sig == signal.SIGKILL and self.stack_dump_on_kill:
                self._dump_stacks()
            if not (sig == signal.SIGINT and self._interrupted):  # a node takes a second Ctrl-C as "now"
                try:
                    self.popen.send_signal(sig)
                except ProcessLookupError:
                    break
            try:
                self.popen.wait(timeout=timeout_s)
                break
            except subprocess.TimeoutExpired:
                continue
        self.returncode = self.popen.wait(timeout=1.0)
        self._close_log()
        return self.returncode

    def discard(self) -> None:
        """Kill the process and remove its log: for a process held before it joined the ROS domain
        (``formation_ros.node.wait_for_release``) that will never run."""
        if self.popen is not None and self.popen.poll() is None:
            self.popen.kill()
        if self.popen is not None:
            self.returncode = self.popen.wait(timeout=5.0)
        self._close_log()
        self.log_path.unlink(missing_ok=True)

    def _dump_stacks(self) -> None:
        """Ask a hung node for its Python stacks (``run_node`` registers faulthandler on SIGUSR1)."""
        try:
            self.popen.send_signal(signal.SIGUSR1)
            self.popen.wait(timeout=1.0)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass

    def _close_log(self) -> None:
        if self._log_file is not None and not self._log_file.closed:
            self._log_file.close()



"""Waiting on what a test can observe instead of sleeping for a fixed time: a condition polled under one
generous deadline, and a child process's output read line by line while it runs. A slow or loaded machine
only makes these waits longer; when the deadline passes they fail naming what never happened. No timing
assertions: the deadlines are there so a broken build fails instead of hanging."""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from typing import Callable

DEADLINE_S = 60.0


def ctrl_c_works() -> None:
    """A child's preexec_fn: SIGINT back to its default, so Python turns it into Ctrl-C (KeyboardInterrupt) even
    when the tests run in a background job, which starts every process with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_until(cond: Callable[[], object], what: str, timeout: float = DEADLINE_S, poll_s: float = 0.02):
    """Polls cond() until it returns something true, and returns that; AssertionError naming `what` after
    `timeout` seconds."""
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"waited {timeout:g} s for {what}, in vain")
        time.sleep(poll_s)


def wait_board_ticks(board, n: int, what: str = "", timeout: float = DEADLINE_S) -> None:
    """An InProcBoard (tests/inproc_board.py): returns once it has run `n` more ticks of its own clock."""
    t0 = board.ticks
    wait_until(lambda: board.ticks >= t0 + n, what or f"{n} ticks of the board", timeout, poll_s=0.005)


class Output:
    """Reads a text-mode child's stdout and stderr (both PIPE) in threads, so a test can wait for a line
    while the child runs, then collect the rest as communicate() would."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.out: list[str] = []
        self.err: list[str] = []
        self._cv = threading.Condition()
        self._threads = [
            threading.Thread(target=self._pump, args=(s, lines), daemon=True)
            for s, lines in ((proc.stdout, self.out), (proc.stderr, self.err))
            if s is not None
        ]
        for t in self._threads:
            t.start()

    def _pump(self, stream, lines: list[str]) -> None:
        for line in stream:
            with self._cv:
                lines.append(line)
                self._cv.notify_all()
        with self._cv:
            self._cv.notify_all()

    def wait_for_line(self, pred: Callable[[str], bool], what: str, timeout: float = DEADLINE_S) -> str:
        """The first stdout line for which pred(line) is true, waiting up to `timeout` s for it; fails when
        the child ends or the deadline passes first (with its stderr in the message)."""
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                for line in self.out:
                    if pred(line):
                        return line
                if self.proc.poll() is not None and not any(t.is_alive() for t in self._threads):
                    raise AssertionError(
                        f"the child ended (exit {self.proc.returncode}) before {what}:\n" + "".join(self.err)[-2000:]
                    )
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(
                        f"waited {timeout:g} s for {what}, in vain; stderr so far:\n" + "".join(self.err)[-2000:]
                    )
                self._cv.wait(min(left, 0.2))

    def communicate(self, timeout: float = DEADLINE_S) -> tuple[str, str]:
        """Waits for the child to end and its output to be read; (stdout, stderr) as text."""
        self.proc.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=timeout)
        with self._cv:
            return "".join(self.out), "".join(self.err)

"""The supervising parent of `sketch2motion worker`: it runs the Celery worker in a forked child
and starts a fresh child, with back-off, whenever that one fails without being asked to stop:
exits wedged (`worker.watchdog.WEDGED_EXIT_CODE`), with an error, or dies of a signal. A child that
exits 0 (a shutdown asked for by a control command) ends the supervisor.

Stop signals (TERM, INT, QUIT) are passed on to the child, whose Celery shutdown they drive,
and the supervisor exits once the child has. The supervisor is a child subreaper (Linux), so pool
processes that outlive their parent come back to it and are killed before a fresh child starts:
no stage keeps running beside its own redelivery. A SIGKILL of the process group (a lost host)
takes the supervisor, the child and its pool at once, and a supervisor killed alone takes its
child along (the child's parent-death signal is SIGKILL).
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import time
from collections.abc import Callable

log = logging.getLogger(__name__)
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGQUIT)
_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36
HEALTHY_RUN_S = 60.0  # a child that lived this long restarts after the first delay again


def _prctl(option: int, value: int) -> bool:
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(option, value, 0, 0, 0) == 0
    except (OSError, AttributeError):  # not Linux
        return False


def become_subreaper() -> bool:
    """Orphaned descendants are re-parented to this process instead of init (Linux only)."""
    return _prctl(_PR_SET_CHILD_SUBREAPER, 1)


def fork_child(run: Callable[[], int]) -> int:
    """Fork; the child runs ``run`` and exits with its code without returning here."""
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_DFL)
        _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)  # a supervisor killed outright takes its worker along
        code = run()
    except SystemExit as exc:
        code = exit_code(exc)
    except BaseException:
        log.exception("worker child failed")
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return 0  # not reached


def exit_code(exc: SystemExit) -> int:
    """The process exit code a SystemExit stands for (None: 0, a message: 1)."""
    return exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1


def kill_leftovers() -> list[int]:
    """SIGKILL and reap every remaining descendant (orphaned pool processes)."""
    import psutil

    leftovers = psutil.Process().children(recursive=True)
    for process in leftovers:
        try:
            process.send_signal(signal.SIGKILL)
        except psutil.Error:
            pass
    psutil.wait_procs(leftovers, timeout=10)
    reap_zombies()
    return [p.pid for p in leftovers]


def reap_zombies() -> None:
    try:
        while os.waitpid(-1, os.WNOHANG)[0] > 0:
            pass
    except ChildProcessError:
        pass


def should_restart(exit_code: int) -> bool:
    """Any failure (the watchdog's code, Celery's "unrecoverable error", a death by signal)
    when no stop was asked for; 0 is a shutdown asked for another way (a control command)."""
    return exit_code != 0


def restart_delay(previous_delay: float, ran_s: float, first_s: float = 1.0, max_s: float = 30.0) -> float:
    """Seconds to wait before the next child: doubles while children die young."""
    return first_s if ran_s >= HEALTHY_RUN_S or previous_delay <= 0 else min(previous_delay * 2, max_s)


def supervise(run: Callable[[], int], *, first_delay_s: float = 1.0) -> int:
    """Run ``run`` in child processes until one ends for a reason other than a wedge; returns
    the exit code for the supervisor."""
    become_subreaper()
    stop_signal: list[int] = []
    child = 0

    def forward(signum, _frame):
        stop_signal.append(signum)
        if child:
            try:
                os.kill(child, signum)
            except ProcessLookupError:
                pass

    for sig in STOP_SIGNALS:
        signal.signal(sig, forward)
    delay = 0.0
    while True:
        started = time.monotonic()
        child = fork_child(run)
        _, status = os.waitpid(child, 0)
        code = os.waitstatus_to_exitcode(status)
        child = 0
        leftovers = kill_leftovers()
        if stop_signal or not should_restart(code):
            return code if code >= 0 else 128 - code
        delay = restart_delay(delay, time.monotonic() - started, first_s=first_delay_s)
        log.warning("worker child exited with %s (leftover processes killed: %s); starting a fresh one "
                    "in %.0f s", code, leftovers, delay)
        deadline = time.monotonic() + delay
        while not stop_signal and time.monotonic() < deadline:
            time.sleep(0.1)
        if stop_signal:
            return 128 + stop_signal[0]

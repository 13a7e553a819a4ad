"""The consumer watchdog's decisions (scripted pings, a hand-driven clock) and the supervisor's
restarts with real forked children (each supervisor runs in a subprocess of its own, so its
signal handlers and subreaper flag stay out of the test process)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from worker.supervisor import exit_code, restart_delay, should_restart
from worker.watchdog import WEDGED_EXIT_CODE, ConsumerWatchdog

REPO = Path(__file__).resolve().parents[2]


class Script:
    """Ping answers in order, and a clock advanced by hand."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.now = 0.0

    def ping(self):
        return self.answers.pop(0)

    def clock(self):
        return self.now


def _run(watchdog: ConsumerWatchdog, script: Script, step_s: float) -> list[bool]:
    verdicts = []
    while script.answers:
        verdicts.append(watchdog.check())
        script.now += step_s
    return verdicts


def test_silence_with_the_broker_up_wedges_after_the_stall_limit():
    script = Script([True, False, False, False, False])
    watchdog = ConsumerWatchdog(ping=script.ping, stall_s=3.0, clock=script.clock)
    # silent from t=1; t=2: 1 s, t=3: 2 s, t=4: 3 s >= limit
    assert _run(watchdog, script, 1.0) == [False, False, False, False, True]
    assert watchdog.silent_for() == pytest.approx(4.0)  # the clock has moved on one step


def test_an_answer_resets_the_silence():
    script = Script([True, False, False, True, False, False, False])  # without the reset: wedged at t=4
    watchdog = ConsumerWatchdog(ping=script.ping, stall_s=2.0, clock=script.clock)
    assert _run(watchdog, script, 1.0) == [False] * 6 + [True]


def test_a_broker_outage_is_not_the_consumers_fault_and_restarts_the_clock():
    # None: the ping could not reach the broker. Silence counts again from the broker's return.
    script = Script([True, False, None, None, None, False, False, False])
    watchdog = ConsumerWatchdog(ping=script.ping, stall_s=2.0, clock=script.clock)
    assert _run(watchdog, script, 1.0) == [False] * 7 + [True]


def test_a_node_that_never_answered_is_not_judged():
    script = Script([False] * 10)
    watchdog = ConsumerWatchdog(ping=script.ping, stall_s=1.0, clock=script.clock)
    assert not any(_run(watchdog, script, 1.0)) and not watchdog.armed


def test_restart_policy():
    assert should_restart(WEDGED_EXIT_CODE) and should_restart(-signal.SIGKILL) and should_restart(1)
    assert not should_restart(0)
    assert [exit_code(SystemExit(c)) for c in (None, 0, 3, "bad option")] == [0, 0, 3, 1]
    assert restart_delay(0.0, ran_s=5.0) == 1.0
    assert [restart_delay(d, ran_s=5.0) for d in (1.0, 2.0, 16.0, 30.0)] == [2.0, 4.0, 30.0, 30.0]
    assert restart_delay(16.0, ran_s=600.0) == 1.0  # a child that lived long starts the series again


SUPERVISED = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from worker.supervisor import supervise

    runs = Path(sys.argv[1])
    codes = [int(c) for c in sys.argv[2].split(",")]

    def child():
        with open(runs, "a") as out:
            out.write(f"{os.getpid()}\\n")
        index = len(runs.read_text().split()) - 1
        code = codes[min(index, len(codes) - 1)]
        if code == -9:                       # die of a signal, leaving a grandchild behind
            if os.fork() == 0:
                time.sleep(60)
                os._exit(0)
            os.kill(os.getpid(), 9)
        if code == 999:                      # run until stopped
            time.sleep(60)
        return code

    sys.exit(supervise(child, first_delay_s=0.05))
""")


def _supervisor(tmp_path, codes: str) -> tuple[subprocess.Popen, Path]:
    runs = tmp_path / "runs"
    runs.write_text("")
    proc = subprocess.Popen([sys.executable, "-c", SUPERVISED, str(runs), codes], cwd=REPO)
    return proc, runs


def test_the_supervisor_restarts_failed_children_and_ends_on_a_clean_exit(tmp_path):
    proc, runs = _supervisor(tmp_path, f"{WEDGED_EXIT_CODE},-9,1,0")
    assert proc.wait(timeout=30) == 0  # wedged, killed, failed: restarted; a clean exit ends it
    pids = runs.read_text().split()
    assert len(pids) == 4 and len(set(pids)) == 4  # a fresh child each time


def test_the_supervisor_kills_what_a_dead_child_left_behind(tmp_path):
    import psutil

    proc, runs = _supervisor(tmp_path, "-9,999")
    deadline = time.monotonic() + 20
    while len(runs.read_text().split()) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    # The first child's grandchild (sleeping 60 s) was re-parented to the supervisor and killed.
    descendants = psutil.Process(proc.pid).children(recursive=True)
    assert len(runs.read_text().split()) == 2 and len(descendants) == 1, descendants
    proc.send_signal(signal.SIGTERM)  # forwarded to the child, which dies of it; no restart
    assert proc.wait(timeout=20) == 128 + signal.SIGTERM
    assert len(runs.read_text().split()) == 2

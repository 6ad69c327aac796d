"""A bench program that fails to start says why (``companion.apps.demo.ChildProgram``)."""

import sys

import pytest

from companion.apps.demo import ChildProgram


def test_a_child_that_exits_before_ready_is_quoted():
    cmd = [sys.executable, "-c", "import sys; sys.exit('--traffic: cannot read x.json')"]
    with pytest.raises(RuntimeError, match=r"did not start: ''; it said: --traffic: cannot read"):
        ChildProgram(cmd, "the simulated autopilot")


def test_a_child_that_says_nothing_readable_is_still_stopped_and_quoted():
    cmd = [sys.executable, "-c", "import sys, time; sys.stderr.buffer.write(b'bad \\xff byte\\n');"
           " sys.stderr.flush(); print('not ready', flush=True); time.sleep(30)"]  # fmt: skip
    with pytest.raises(RuntimeError, match="'not ready'; it said: bad \ufffd byte"):
        ChildProgram(cmd, "a child")


def test_a_silent_child_that_gives_no_ready_line_times_out_and_is_stopped():
    cmd = [sys.executable, "-c", "import time; time.sleep(30)"]
    with pytest.raises(RuntimeError, match="no READY line in 0.5 s; it said nothing"):
        ChildProgram(cmd, "a child", ready_timeout_s=0.5)


def test_a_ready_child_starts_and_stops():
    cmd = [sys.executable, "-c", "import sys, time; print('READY x:1', flush=True); "
           "print('log line', file=sys.stderr, flush=True); time.sleep(30)"]  # fmt: skip
    child = ChildProgram(cmd, "a child")
    assert child.ready == "READY x:1"
    child.stop()
    assert child.proc.poll() is not None and child.stderr.closed

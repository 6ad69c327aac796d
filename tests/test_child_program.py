"""A bench program that fails to start says why (``companion.apps.demo.ChildProgram``)."""

import sys

import pytest

from companion.apps.demo import ChildProgram


def test_a_child_that_exits_before_ready_is_quoted():
    cmd = [sys.executable, "-c", "import sys; sys.exit('--traffic: cannot read x.json')"]
    with pytest.raises(RuntimeError, match=r"did not start: ''; it said: --traffic: cannot read"):
        ChildProgram(cmd, "the simulated autopilot")


def test_a_ready_child_starts_and_stops():
    cmd = [sys.executable, "-c", "import sys, time; print('READY x:1', flush=True); "
           "print('log line', file=sys.stderr, flush=True); time.sleep(30)"]  # fmt: skip
    child = ChildProgram(cmd, "a child")
    assert child.ready == "READY x:1"
    child.stop()
    assert child.proc.poll() is not None

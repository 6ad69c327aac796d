"""The companion's timebase: the one clock its waits, timeouts and latencies are measured on.

Every wait of the companion (a protocol reply, a COMMAND_ACK, a telemetry condition, the monitor
period) and every timeout and latency it measures goes through one ``Timebase``. Against a real
autopilot that is the wall clock (``WallTimebase``). Against the simulated autopilot run in
lock-step (``sitl_tests.sim.lockstep``) it is the simulation's time, which advances only while the
companion waits: a busy machine then slows the simulation down instead of changing what the
companion sees and decides, and the same seed gives the same flight at any speed.

The contract, for a caller holding ``cond`` (a ``threading.Condition``)::

    start = tb.monotonic()
    while not predicate():
        left = start + timeout_s - tb.monotonic()
        if left <= 0:
            break                                      # timed out
        tb.wait(cond, left, tb.monotonic() - start)    # on notify, or after at most ``left``

``waited_s`` (how long this wait has lasted) lets a lock-step timebase take small steps while a
reply is likely and larger ones in a long wait.

``spent(compute_s)`` tells the timebase that the caller just computed for ``compute_s`` seconds of
nominal work (a plan): on the wall clock that time has passed already; in lock-step the
simulation is advanced by it, so the vehicle flies on while the companion plans, as in real life.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Timebase(Protocol):
    """Seconds on the companion's clock (see the module docstring)."""

    @property
    def lockstep(self) -> bool:
        """True when time advances only as the companion waits (a simulation in lock-step)."""

    def monotonic(self) -> float:
        """Seconds, never decreasing."""

    def wait(self, cond: threading.Condition, timeout_s: float, waited_s: float = 0.0) -> None:
        """With ``cond`` held: return after a notify of ``cond`` or at most ``timeout_s``."""

    def sleep(self, duration_s: float) -> None:
        """Let ``duration_s`` seconds pass."""

    def spent(self, compute_s: float) -> None:
        """Account for ``compute_s`` seconds of computing that just happened."""


class WallTimebase:
    """The wall clock: ``time.monotonic()``, ``Condition.wait``, ``time.sleep``."""

    lockstep = False

    def monotonic(self) -> float:
        return time.monotonic()

    def wait(self, cond: threading.Condition, timeout_s: float, waited_s: float = 0.0) -> None:
        cond.wait(max(0.0, timeout_s))

    def sleep(self, duration_s: float) -> None:
        time.sleep(max(0.0, duration_s))

    def spent(self, compute_s: float) -> None:
        """Nothing to do: the wall clock ran while the caller computed."""


WALL = WallTimebase()

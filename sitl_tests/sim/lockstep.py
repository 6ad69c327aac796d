"""Lock-step: the simulated autopilot advances only when its client lets it.

Started with ``--lockstep``, the sim no longer follows the wall clock. A client grants it time
with ``COMMAND_LONG`` command ``LOCKSTEP_COMMAND`` (MAV_CMD_USER_1, addressed to the sim):
param1 = a grant number, param2 = whole seconds and param3 = milliseconds of the sim time to
advance to. The sim handles everything the client sent before the grant, steps its physics up to
that time (sending the telemetry and traffic of those steps), and answers with COMMAND_ACK
(command ``LOCKSTEP_COMMAND``, result 0, result_param2 = the grant number) after all of it. Grants
and their ACKs bypass the link faults (loss, outages): they are the test bench's clock, not
MAVLink traffic. A grant for a time already reached is answered at once (a resend is harmless).

``LockstepTimebase`` is the client side, a ``companion.mavlink.timebase.Timebase``: the
companion's waits advance the sim instead of sleeping, so every timeout, latency and decision is
on the sim's clock, whatever the load on the machine. A wait advances by what has been waited so
far (at least ``min_step_s``, at most ``max_step_s``), a long wait in few grants. ``speedup``
caps the pace (sim seconds per wall second) without changing anything the companion sees.

Repeatable: the same client flies the same flight at any load. A wait after the client sent
something first synchronises: a grant to the time already reached, which the sim answers after
everything sent before it, the replies with it, so the caller looks again with every reply in
and no sim time spent (``sync``). Without it a reply cost ``min_step_s`` when it came after the
caller's first look and nothing when it came before, as the threads happened to run, and the
flight went on shifted by that (a straight flight's AUTO started 50 ms apart in two runs).

A grant that changes nothing is not sent: the sim steps its physics every ``STEP_MS`` (from 0),
and between two steps it only answers what it receives, whether granted or not. So a grant to a
time before the sim's next step, when the client has sent nothing since the last grant was
answered, would be answered at once with nothing new; the timebase moves its clock to that time
without the round trip (``skipped`` counts them). Everything the client sees, and when on its
clock, is the same (a companion's flight spent 30 % of its grants so).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from typing import Any

LOCKSTEP_COMMAND = 31010  # MAV_CMD_USER_1
STEP_MS = 50  # the sim's physics step (sitl_tests/sim/server.py PHYSICS_DT_S), ms
SIM_SYSID, SIM_COMPID = 1, 1


def grant_time_s(msg: Any) -> float:
    """The sim time (s) a grant asks for."""
    return float(msg.param2) + float(msg.param3) / 1000.0


class LockstepError(RuntimeError):
    """The simulation did not answer a time grant."""


class LockstepTimebase:
    """The client of a lock-step sim as the companion's timebase (module docstring)."""

    lockstep = True

    def __init__(
        self,
        min_step_s: float = 0.005,
        max_step_s: float = 0.05,
        speedup: float | None = None,
        reply_timeout_s: float = 20.0,
        resend_s: float = 0.5,
    ) -> None:
        self.min_step_s = min_step_s
        self.max_step_s = max_step_s
        self.speedup = speedup
        self.reply_timeout_s = reply_timeout_s
        self.resend_s = resend_s
        self._t_ms = 0  # granted and acknowledged sim time
        self._seq = 0
        self._acked = 0
        self._cond = threading.Condition()
        self._advancing = threading.RLock()
        self._link: Any = None
        self._wall0: float | None = None
        self._granted_ms = 0  # the last grant sent
        self._sent_at_ack = -1  # the link's sent count when that grant was answered
        self._answered = 0  # grants answered (a sync moves no clock, a joiner waits on this)
        self.grants = 0
        self.skipped = 0

    def bind(self, link: Any) -> None:
        """Use ``link`` (a ``companion.mavlink.link.MavLink`` built with this timebase)."""
        self._link = link
        link.subscribe("COMMAND_ACK", self._on_ack)

    def _on_ack(self, msg: Any) -> None:
        if msg.command != LOCKSTEP_COMMAND:
            return
        with self._cond:
            self._acked = max(self._acked, int(getattr(msg, "result_param2", 0)))
            self._cond.notify_all()

    # ---- Timebase -----------------------------------------------------------------------------
    def monotonic(self) -> float:
        return self._t_ms / 1000.0

    def wait(self, cond: threading.Condition, timeout_s: float, waited_s: float = 0.0) -> None:
        """Advance the sim by a step; or, while another thread advances it, wait for that
        grant instead (time passes for every waiter alike: one thread that keeps granting
        must not run the clock past another whose reply is in, as on a busy machine)."""
        step = min(timeout_s, max(self.min_step_s, min(waited_s, self.max_step_s)))
        cond.release()
        try:
            if self._advancing.acquire(blocking=False):
                try:
                    if self._link is not None and self._link.sent != self._sent_at_ack:
                        self.sync()  # the replies first (module docstring); the caller looks again
                    else:
                        self.advance(step)
                finally:
                    self._advancing.release()
            else:
                self._join_grant()
        finally:
            cond.acquire()

    def _join_grant(self) -> None:
        """Wait until the grant another thread is waiting for has been answered."""
        with self._cond:
            n = self._answered
            self._cond.wait_for(lambda: self._answered != n, timeout=0.05)  # wall s

    def sleep(self, duration_s: float) -> None:
        end_ms = self._t_ms + round(max(duration_s, 0.0) * 1000.0)
        while self._t_ms < end_ms:
            self.advance(min((end_ms - self._t_ms) / 1000.0, self.max_step_s))

    def spent(self, compute_s: float) -> None:
        """The vehicle flies on for the time the companion computed (nominal, not wall)."""
        self.sleep(compute_s)

    @contextlib.contextmanager
    def free_running(self, speedup: float = 10.0) -> Iterator[None]:
        """Keep the sim running at ``speedup`` from a thread of its own (for another client
        that talks to the sim while the companion does not wait, e.g. after a flight)."""
        stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self.advance(self.max_step_s)
                stop.wait(self.max_step_s / speedup)

        thread = threading.Thread(target=run, name="lockstep-free-run", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()

    # ---- grants ---------------------------------------------------------------------------
    def advance(self, step_s: float) -> None:
        """Let the sim run ``step_s`` seconds (at least 1 ms) and wait until everything it sent
        meanwhile has been handled by the link."""
        with self._advancing:
            self._grant(self._t_ms + max(1, round(step_s * 1000.0)))

    def sync(self) -> None:
        """A grant to the time already reached: when it returns, the sim has answered everything
        the client sent before it (no sim time passes)."""
        with self._advancing:
            self._grant(self._t_ms)

    def _grant(self, target_ms: int) -> None:
        link = self._link
        if link is None:
            raise LockstepError("LockstepTimebase.bind(link) was not called")
        with self._advancing:
            self._pace(target_ms)
            if (target_ms // STEP_MS == self._granted_ms // STEP_MS
                    and link.sent == self._sent_at_ack):  # fmt: skip
                with self._cond:  # nothing to step, nothing to answer (module docstring)
                    self._t_ms = target_ms
                    self._answered += 1
                    self._cond.notify_all()
                self.skipped += 1
                return
            self._granted_ms = max(self._granted_ms, target_ms)
            self._seq += 1
            seq = self._seq
            self.grants += 1
            self._send_grant(seq, target_ms)
            start = time.monotonic()
            next_resend = start + self.resend_s
            while True:
                with self._cond:
                    if self._acked >= seq:
                        break
                    now = time.monotonic()
                    if now - start > self.reply_timeout_s:
                        raise LockstepError(
                            f"the simulation did not answer time grant {seq} "
                            f"(to {target_ms / 1000:.3f} s) within {self.reply_timeout_s:g} s"
                        )
                    if link.running:
                        self._cond.wait(max(0.0, next_resend - now))
                if not link.running:
                    link.poll(0.01)
                if time.monotonic() >= next_resend:
                    self._send_grant(seq, target_ms)
                    next_resend += self.resend_s
            with self._cond:
                self._t_ms = target_ms
                self._sent_at_ack = link.sent
                self._answered += 1
                self._cond.notify_all()

    def _pace(self, target_ms: int) -> None:
        if self.speedup is None:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - self._t_ms / 1000.0 / self.speedup
        ahead = self._wall0 + target_ms / 1000.0 / self.speedup - now
        if ahead > 0:
            time.sleep(ahead)

    def _send_grant(self, seq: int, target_ms: int) -> None:
        link = self._link
        link.send(
            link.mav.command_long_encode(
                SIM_SYSID,
                SIM_COMPID,
                LOCKSTEP_COMMAND,
                0,
                float(seq),
                float(target_ms // 1000),
                float(target_ms % 1000),
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )

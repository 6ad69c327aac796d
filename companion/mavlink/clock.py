"""The companion's time base: the autopilot's clock (time_boot_ms), seconds since its boot.

Contract ("Time"): against a sped-up simulation the vehicle's clock runs ``speedup`` times faster
than the wall, so every time stamp the companion makes is on the vehicle clock. ``VehicleClock``
estimates it from (time_boot_ms, local monotonic receive time) pairs of the autopilot's messages:

* rate: least-squares slope of boot time over monotonic time in a sliding window (1.0 until two
  samples span ``min_rate_span_s``);
* offset: the upper envelope of ``boot_s - rate * mono_s`` over the last ``offset_window_s``, i.e.
  the least-delayed samples (receive latency only ever makes a sample look older, as in NTP);
* ``now_s()`` = rate * mono + offset, never decreasing within an epoch.

Before the first sample, and whenever the vehicle is silent, it extrapolates with the last rate from
the last sample (wall-clock fallback; with no sample at all: monotonic seconds since creation).
``epoch`` increases whenever the time base changes (first vehicle sample, autopilot reboot), so
users holding time stamps (tracks) know to discard them. SYSTEM_TIME (time_unix_usec with
time_boot_ms) gives the vehicle's Unix time; without it ``to_unix`` falls back to the wall clock.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np


class VehicleClock:
    """Vehicle time in seconds since the autopilot booted, estimated from its time_boot_ms."""

    def __init__(
        self,
        rate_window_s: float = 30.0,
        offset_window_s: float = 2.0,
        min_rate_span_s: float = 0.5,
        reboot_jump_s: float = 1.0,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self._rate_window_s = rate_window_s
        self._offset_window_s = offset_window_s
        self._min_rate_span_s = min_rate_span_s
        self._reboot_jump_s = reboot_jump_s
        self._mono = monotonic
        self._wall = wall
        self._lock = threading.Lock()
        self._created_mono = monotonic()
        self._samples: deque[tuple[float, float]] = deque()  # (mono_s, boot_s)
        self._rate = 1.0
        self._offset = -self._created_mono  # fallback: seconds since creation
        self._last_boot_s: float | None = None
        self._last_now_s = -np.inf
        self._unix_minus_boot_s: float | None = None
        self.epoch = 0

    @property
    def synced(self) -> bool:
        """True once a vehicle time sample has been seen."""
        return self._last_boot_s is not None

    @property
    def rate(self) -> float:
        """Estimated vehicle seconds per wall second (the sim's speedup)."""
        return self._rate

    def observe_boot_ms(self, time_boot_ms: int, rx_mono_s: float | None = None) -> None:
        """Feed one autopilot time_boot_ms (ms) received at local monotonic time ``rx_mono_s``."""
        mono = self._mono() if rx_mono_s is None else rx_mono_s
        boot_s = time_boot_ms * 1e-3
        with self._lock:
            if self._last_boot_s is None or boot_s < self._last_boot_s - self._reboot_jump_s:
                # First sample, or the autopilot rebooted: a new time base.
                self._samples.clear()
                self._rate = 1.0 if self._last_boot_s is None else self._rate
                self._last_now_s = -np.inf
                self._unix_minus_boot_s = None
                self.epoch += 1
                self._last_boot_s = boot_s
            self._last_boot_s = max(boot_s, self._last_boot_s)
            self._samples.append((mono, boot_s))
            while self._samples and self._samples[0][0] < mono - self._rate_window_s:
                self._samples.popleft()
            self._refit()

    def _refit(self) -> None:
        arr = np.asarray(self._samples)
        mono, boot = arr[:, 0], arr[:, 1]
        if mono[-1] - mono[0] >= self._min_rate_span_s:
            m0 = mono.mean()
            dm = mono - m0
            slope = float(np.dot(dm, boot - boot.mean()) / np.dot(dm, dm))
            if slope > 0.0:
                self._rate = slope
        recent = mono >= mono[-1] - self._offset_window_s
        self._offset = float(np.max(boot[recent] - self._rate * mono[recent]))

    def observe_system_time(self, time_unix_usec: int, time_boot_ms: int) -> None:
        """Feed SYSTEM_TIME: the vehicle's Unix time (us) at its boot time (ms); 0 = unknown."""
        if time_unix_usec <= 0:
            return
        with self._lock:
            self._unix_minus_boot_s = time_unix_usec * 1e-6 - time_boot_ms * 1e-3

    def now_s(self) -> float:
        """Current vehicle time (s since boot), or the fallback time base before any sample."""
        mono = self._mono()
        with self._lock:
            t = self._rate * mono + self._offset
            t = max(t, self._last_now_s)
            self._last_now_s = t
            return t

    def to_unix(self, t_s: float) -> float:
        """Unix time (s) of vehicle time ``t_s``: from SYSTEM_TIME if seen, else the wall clock."""
        with self._lock:
            if self._unix_minus_boot_s is not None:
                return t_s + self._unix_minus_boot_s
            rate = self._rate
        return self._wall() - (self.now_s() - t_s) / rate

"""The companion's time base: the autopilot's clock (time_boot_ms), seconds since its boot.

Contract ("Time"): against a sped-up simulation the vehicle's clock runs ``speedup`` times faster
than the wall, so every time stamp the companion makes is on the vehicle clock. ``VehicleClock``
estimates it from (time_boot_ms, local monotonic receive time) pairs of the autopilot's messages:

* samples: at most one every ``sample_gap_s`` of receive time, the least-delayed of those that
  arrive within it (after a stall the receive thread takes a backlog in one go: its last
  message is the freshest, its first the stalest);
* rate: the slope of the samples' upper convex hull in a sliding window (``upper_hull_rate``;
  1.0 until the samples span ``min_rate_span_s``, 2 s: a rate fitted on less, under 0.3 s of
  jitter, was tens of percent off and an early stall multiplied it), refitted every
  ``rate_refit_s``;
* offset: the upper envelope of ``boot_s - rate * mono_s`` over the last ``offset_window_s``, i.e.
  the least-delayed samples (receive latency only ever makes a sample look older, as in NTP);
* ``now_s()`` = rate * mono + offset, never decreasing within an epoch.

Under receive jitter of up to 0.3 s and a stall of 1-2 s (``tests/test_clock.py``) the error
stays within 0.5 s on a vehicle at real time, whenever the stall comes, and on one sped up 5x
once the rate is fitted; the estimator before (a least-squares rate from 0.5 s of samples, the
first sample of each 20 ms kept) was 0.75-1.1 s off at real time after an early stall. Before
the rate is fitted a sped-up vehicle's clock is extrapolated at 1.0 (right on a real vehicle
and in lock-step, where the timebase is the sim's).

Before the first sample, and whenever the vehicle is silent, it extrapolates with the last rate from
the last sample (wall-clock fallback; with no sample at all: monotonic seconds since creation).
``epoch`` increases whenever the time base changes (first vehicle sample, autopilot reboot), so
users holding time stamps (tracks) know to discard them. SYSTEM_TIME (time_unix_usec with
time_boot_ms) gives the vehicle's Unix time; without it ``to_unix`` falls back to the wall clock.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np


def upper_hull_rate(samples) -> float | None:
    """The slope of the line above every (mono_s, boot_s) sample that is nearest them on
    average: the edge of their upper convex hull over the mean receive time (a linear
    programme's solution, Moon, Skelly and Towsley's skew estimator). Receive latency only ever
    moves a sample right (later), so the least-delayed samples span the hull, and a burst of
    late ones after a stall falls below it instead of bending the fit. None without an edge."""
    hull: list[tuple[float, float]] = []
    for m, b in samples:  # monotone chain over samples in receive order
        while len(hull) >= 2:
            (m0, b0), (m1, b1) = hull[-2], hull[-1]
            if (m1 - m0) * (b - b0) - (b1 - b0) * (m - m0) < 0.0:
                break  # a right turn: hull[-1] stays on the upper hull
            hull.pop()
        hull.append((m, b))
    mean = sum(m for m, _ in samples) / len(samples)
    for (m0, b0), (m1, b1) in itertools.pairwise(hull):
        if m1 >= mean and m1 > m0:
            return (b1 - b0) / (m1 - m0)
    return None


class VehicleClock:
    """Vehicle time in seconds since the autopilot booted, estimated from its time_boot_ms."""

    def __init__(
        self,
        rate_window_s: float = 30.0,
        offset_window_s: float = 2.0,
        min_rate_span_s: float = 2.0,
        reboot_jump_s: float = 1.0,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        sample_gap_s: float = 0.02,
        rate_refit_s: float = 0.2,
    ) -> None:
        self._rate_window_s = rate_window_s
        self._offset_window_s = offset_window_s
        self._min_rate_span_s = min_rate_span_s
        self._sample_gap_s = sample_gap_s
        self._rate_refit_s = rate_refit_s
        self._rate_fit_mono = -np.inf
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
                self._rate_fit_mono = -np.inf
                self._rate = 1.0 if self._last_boot_s is None else self._rate
                self._last_now_s = -np.inf
                self._unix_minus_boot_s = None
                self.epoch += 1
                self._last_boot_s = boot_s
            self._last_boot_s = max(boot_s, self._last_boot_s)
            samples = self._samples
            if samples and mono - samples[-1][0] < self._sample_gap_s:
                last_mono, last_boot = samples[-1]
                if boot_s - last_boot <= self._rate * (mono - last_mono):
                    return  # no fresher than the gap's sample: nothing changes
                samples[-1] = (mono, boot_s)
            else:
                samples.append((mono, boot_s))
            while samples and samples[0][0] < mono - self._rate_window_s:
                samples.popleft()
            self._refit(mono)

    def _refit(self, mono_s: float) -> None:
        samples = self._samples
        span = samples[-1][0] - samples[0][0]
        if span >= self._min_rate_span_s and mono_s - self._rate_fit_mono >= self._rate_refit_s:
            self._rate_fit_mono = mono_s
            slope = upper_hull_rate(samples)
            if slope is not None and slope > 0.0:
                self._rate = slope
        arr = np.asarray(samples)
        mono, boot = arr[:, 0], arr[:, 1]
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

"""Plot buffers, decimation, update throttling and gain-field parsing (no ROS, no viser)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from jointctl_ros.core.safety import all_finite


class PlotBuffer:
    """The last ``window`` seconds of ``n_series`` signals sampled at common times.

    A browser chart needs a few hundred points, while ``~/controller_state`` brings up to
    1000 samples per simulated second: :class:`PlotBuffer` keeps the last ``window`` seconds
    in a preallocated ring and hands out a min/max-decimated copy, so a short spike (a push)
    survives the decimation instead of falling between two kept samples.

    Args:
        n_series: number of signals (e.g. one per joint).
        window: time span kept [s, the samples' own time base].
        capacity: ring size [samples]; older samples are overwritten first.
    """

    def __init__(self, n_series: int, window: float = 10.0, capacity: int = 4096) -> None:
        if n_series < 1:
            raise ValueError(f"n_series must be >= 1 (got {n_series})")
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"window must be a positive number of seconds (got {window})")
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2 (got {capacity})")
        self.n_series = n_series
        self.window = window
        self._t = np.zeros(capacity)
        self._y = np.zeros((capacity, n_series))
        self._start = 0  # index of the oldest sample
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        self._start = self._count = 0

    def append(self, t: float, values: Sequence[float] | np.ndarray) -> None:
        """Add one sample at time ``t`` [s]; a time going backwards (a restarted clock)
        starts the plot over, and non-finite values are stored as NaN (a gap)."""
        if self._count and t < self._t[(self._start + self._count - 1) % len(self._t)]:
            self.clear()
        capacity = len(self._t)
        i = (self._start + self._count) % capacity
        self._t[i] = t
        row = np.asarray(values, dtype=float)
        if row.shape != (self.n_series,):
            raise ValueError(f"expected {self.n_series} values, got shape {row.shape}")
        self._y[i] = row
        if not all_finite(row):
            self._y[i][~np.isfinite(row)] = np.nan
        if self._count < capacity:
            self._count += 1
        else:
            self._start = (self._start + 1) % capacity
        # Drop what fell out of the window (the ring is in time order).
        while self._count > 1 and self._t[self._start] < t - self.window:
            self._start = (self._start + 1) % capacity
            self._count -= 1

    def _ordered(self) -> tuple[np.ndarray, np.ndarray]:
        idx = (self._start + np.arange(self._count)) % len(self._t)
        return self._t[idx], self._y[idx]

    def decimated(self, max_points: int) -> tuple[np.ndarray, ...]:
        """(t, y_0, ..., y_{n-1}), at most ``max_points`` long (≥ 2), in time order.

        Each bucket of consecutive samples becomes two points, its minimum at the
        bucket's first time and its maximum at its last, per series: the envelope of
        the signal, and every extreme value, survive.
        """
        if max_points < 2:
            raise ValueError(f"max_points must be >= 2 (got {max_points})")
        t, y = self._ordered()
        if len(t) <= max_points:
            return (t.copy(), *(y[:, k].copy() for k in range(self.n_series)))
        buckets = max_points // 2
        starts = (np.arange(buckets) * len(t)) // buckets
        ends = np.append(starts[1:], len(t)) - 1
        t_out = np.empty(2 * buckets)
        t_out[0::2], t_out[1::2] = t[starts], t[ends]
        lo = np.fmin.reduceat(y, starts, axis=0)  # fmin/fmax skip NaN gaps
        hi = np.fmax.reduceat(y, starts, axis=0)
        series = []
        for k in range(self.n_series):
            s = np.empty(2 * buckets)
            s[0::2], s[1::2] = lo[:, k], hi[:, k]
            series.append(s)
        return (t_out, *series)

    def peak_abs(self) -> float:
        """max |y| over the window and all series (0 when empty or all NaN)."""
        if not self._count:
            return 0.0
        _t, y = self._ordered()
        peak = np.nanmax(np.abs(y)) if np.any(np.isfinite(y)) else 0.0
        return float(peak)


class Throttle:
    """At most ``max_hz`` events per second on a caller-supplied monotonic clock [s]."""

    def __init__(self, max_hz: float) -> None:
        if not (math.isfinite(max_hz) and max_hz > 0):
            raise ValueError(f"max_hz must be a positive rate (got {max_hz})")
        self.period = 1.0 / max_hz
        self._next = -math.inf

    def ready(self, now: float) -> bool:
        if now < self._next:
            return False
        # From now, not from the missed deadline: a stall does not cause a burst.
        self._next = now + self.period
        return True


def parse_joint_values(texts: Sequence[str], joints: Sequence[str], what: str) -> list[float]:
    """The per-joint text fields of one gain -> floats, or ValueError naming the field.

    The sign and size rules are the controller's: it refuses a bad value with its own
    reason, which the page then shows. Only what is not a finite number is refused here.
    """
    if len(texts) != len(joints):
        raise ValueError(f"{what}: {len(texts)} fields for {len(joints)} joints")
    values = []
    for text, joint in zip(texts, joints, strict=True):
        try:
            value = float(text.strip())
        except ValueError:
            raise ValueError(f"{what} of joint {joint!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{what} of joint {joint!r}: {text!r} is not a finite number")
        values.append(value)
    return values


def per_joint(value: Any, n: int) -> list[float]:
    """A parameter value (one number, broadcast, or one per joint) -> n floats."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return [float(value)] * n
    values = [float(v) for v in value]
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise ValueError(f"expected 1 or {n} values, got {len(values)}")
    return values


def format_number(value: float) -> str:
    """A gain for a text field: short, and reads back as the same float."""
    text = f"{value:.6g}"
    return text if float(text) == value else repr(value)

"""Real-time hygiene of a per-step loop: cycle-time statistics, GC pauses, SCHED_FIFO."""

from __future__ import annotations

import gc
import math
import os
import time
from array import array
from typing import Any

import numpy as np

# No rclpy here: the nodes report these figures in ``/diagnostics``.


class CycleStats:
    """Cycle times [s] of a loop in a preallocated ring, summarised per report period.

    Args:
        budget: a cycle longer than this [s] is an overrun.
        capacity: cycles held per period (older ones are overwritten, still counted).
        answer_times: also keep, per cycle, the time to its answer (a controller's state
            taken -> command published; NaN for a cycle without one), reported as
            ``answer_time_*``.
    """

    def __init__(self, budget: float, capacity: int = 8192, answer_times: bool = False) -> None:
        self.budget = budget
        # array, not numpy: storing one float is a plain C store, no numpy scalar machinery.
        self._ring = array("d", bytes(8 * capacity))
        self._answers = array("d", bytes(8 * capacity)) if answer_times else None
        self._capacity = capacity
        self._count = 0  # cycles in this period
        self._overruns = 0
        self._max = 0.0

    def add(self, seconds: float, answer: float = math.nan) -> None:
        """One cycle of ``seconds``; ``answer`` [s] is its answer time (with answer_times)."""
        i = self._count % self._capacity
        self._ring[i] = seconds
        if self._answers is not None:
            self._answers[i] = answer
        self._count += 1
        if seconds > self._max:
            self._max = seconds
            if seconds > self.budget:
                self._overruns += 1
        elif seconds > self.budget:
            self._overruns += 1

    def report(self) -> dict[str, Any]:
        """Median, p99, max [µs] and overruns of the cycles since the last report; resets."""
        count = self._count
        held = min(count, self._capacity)
        out = self._summary("cycle", count, np.frombuffer(self._ring, count=held))
        out["cycle_time_max_us"] = round(1e6 * self._max, 1)
        out["cycle_overruns"] = self._overruns
        if self._answers is not None:
            answers = np.frombuffer(self._answers, count=held)
            answers = answers[np.isfinite(answers)]
            # Of the held cycles (all of them, up to `capacity` a period): the cycle's
            # max and overruns are kept per cycle, these only at report time.
            out.update(self._summary("answer", answers.shape[0], answers))
            some = answers.shape[0] > 0
            out["answer_time_max_us"] = round(1e6 * float(answers.max()), 1) if some else 0.0
            out["answer_overruns"] = int(np.count_nonzero(answers > self.budget))
        self._count = self._overruns = 0
        self._max = 0.0
        return out

    def _summary(self, name: str, count: int, seconds: np.ndarray) -> dict[str, Any]:
        """``<name>s_in_period``, median and p99 [µs] of ``seconds`` (0 when empty), budget."""
        some = seconds.shape[0] > 0
        return {
            f"{name}s_in_period": count,
            f"{name}_time_median_us": round(1e6 * float(np.median(seconds)), 1) if some else 0.0,
            f"{name}_time_p99_us": (
                round(1e6 * float(np.percentile(seconds, 99)), 1) if some else 0.0
            ),
            f"{name}_budget_us": round(1e6 * self.budget, 1),
        }


class GcWatch:
    """Times every garbage collection of the process (gc.callbacks); frees start-up objects.

    :meth:`freeze` moves everything alive after start-up into the permanent generation,
    so that the full collections a long run still triggers do not walk it again.
    """

    def __init__(self) -> None:
        self.collections = 0
        self.max_pause = 0.0  # [s] over the process's life
        self.period_max = 0.0  # [s] since the last report
        self._start = 0.0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._start = time.perf_counter()
            return
        pause = time.perf_counter() - self._start
        self.collections += 1
        self.period_max = max(self.period_max, pause)
        self.max_pause = max(self.max_pause, pause)

    def freeze(self) -> None:
        gc.collect()
        gc.freeze()

    def report(self) -> dict[str, Any]:
        out = {
            "gc_collections": self.collections,
            "gc_pause_max_us": round(1e6 * self.period_max, 1),
            "gc_pause_max_ever_us": round(1e6 * self.max_pause, 1),
        }
        self.period_max = 0.0
        return out

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)


def set_fifo_priority(priority: int) -> str | None:
    """Give the calling thread SCHED_FIFO ``priority``; None if done, else why not."""
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return (
            f"SCHED_FIFO priority {priority} refused ({exc}); the loop runs with normal "
            "scheduling (grant CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf)"
        )
    return None

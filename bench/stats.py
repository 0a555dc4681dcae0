"""Summaries of timing samples and the A/B rounds every benchmark here uses."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def summary(samples: Sequence[float] | np.ndarray, scale: float = 1.0) -> dict[str, float]:
    """median, p99, max, mean and count of ``samples`` × ``scale`` (e.g. 1e-3 for ns → µs)."""
    a = np.asarray(samples, dtype=float) * scale
    if a.size == 0:
        return {"n": 0, "median": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


def ratio(candidate: Mapping[str, float], baseline: Mapping[str, float]) -> dict[str, float]:
    """candidate / baseline for median and p99 (two summaries of the same run)."""
    out = {}
    for key in ("median", "p99"):
        b = baseline[key]
        out[key] = float(candidate[key] / b) if b and math.isfinite(b) else math.nan
    return out


def interleaved(candidates: Mapping[str, Callable[[], T]], rounds: int) -> dict[str, list[T]]:
    """Call each candidate once per round, rotating the order; collect what each returns.

    The machine is shared and noisy, so a candidate is never compared with a baseline
    measured at another time: each round measures every candidate once, in an order that
    rotates from round to round, and ratios are taken round by round.

    Each callable runs one measurement (e.g. a timed batch) and returns its value.
    """
    names = list(candidates)
    samples: dict[str, list[T]] = {name: [] for name in names}
    for r in range(rounds):
        shift = r % len(names)
        for name in names[shift:] + names[:shift]:
            samples[name].append(candidates[name]())
    return samples


def per_round_ratio(samples: Mapping[str, Sequence[float]], num: str, den: str) -> float:
    """Median over rounds of samples[num][r] / samples[den][r]."""
    a = np.asarray(samples[num], dtype=float)
    b = np.asarray(samples[den], dtype=float)
    return float(np.median(a / b))


def rounded(obj: Any, digits: int = 4) -> Any:
    """Floats rounded to ``digits`` significant digits, recursively (compact JSON)."""
    if isinstance(obj, float):
        if not math.isfinite(obj) or obj == 0.0:
            return obj
        return float(f"{obj:.{digits}g}")
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj

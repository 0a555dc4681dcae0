"""The demo's motion: a smooth swing of every joint around a start pose, inside its limits."""

from __future__ import annotations

import math
from collections.abc import Sequence

DEMO_PERIOD = 4.0  # [s] simulated, one swing of the demo trajectory


def demo_waypoints(
    q_start: Sequence[float], lower: Sequence[float], upper: Sequence[float]
) -> tuple[list[float], list[list[float]], list[list[float]], list[list[float]]]:
    """A smooth swing of every joint around ``q_start`` [rad], at rest at both ends.

    q(t) = q_start + A f(2πt/T) with f(θ) = sin θ (1 − cos θ) / 2: out one way, then the
    other, back to the start, with continuous acceleration (so the feedforward torque of
    the model-based laws is continuous too). Sampled every 0.1 s with exact velocities
    and accelerations (quintic segments). The amplitude is shrunk per joint to stay
    0.1 rad inside its limits. Returns (times [s], positions, velocities, accelerations).
    """
    period, spacing, amplitude = DEMO_PERIOD, 0.1, 0.35
    peak = 0.65  # max |f|, at θ = ±2π/3
    amps = []
    for q, lo, hi in zip(q_start, lower, upper, strict=True):
        room = min(q - lo, hi - q) - 0.1
        amps.append(max(0.0, min(amplitude, room / peak)))
    w = 2 * math.pi / period
    times, positions, velocities, accelerations = [], [], [], []
    for k in range(1, round(period / spacing) + 1):
        t = k * spacing
        th = w * t
        f = math.sin(th) * (1 - math.cos(th)) / 2
        df = (math.cos(th) - math.cos(2 * th)) / 2
        ddf = (2 * math.sin(2 * th) - math.sin(th)) / 2
        times.append(t)
        positions.append([q + a * f for q, a in zip(q_start, amps, strict=True)])
        velocities.append([a * w * df for a in amps])
        accelerations.append([a * w * w * ddf for a in amps])
    return times, positions, velocities, accelerations

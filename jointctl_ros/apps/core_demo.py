"""ROS-free demo of the core: the tracking laws on the iiwa, closed loop on the rigid-body model."""

# ``jointctl-core-demo`` integrates each law with
# :func:`jointctl_ros.analysis.numeric_sim.simulate` (RK4, no physics engine, exact model)
# on two scenarios and prints a tracking table:
#
# * regulation: start 0.1 rad away from a stationary goal on every joint;
# * tracking: follow q_d(t) = q0 + A sin(2π f t) on every joint, starting on it.
#
# PD + gravity has no feedforward, so it lags a moving reference; inverse dynamics and
# impedance control carry q̈_d and track it closely. That contrast is the point of the demo.

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jointctl_ros import version_text
from jointctl_ros.analysis.numeric_sim import simulate
from jointctl_ros.core import robots
from jointctl_ros.core.laws import law_class, make_law, tracking_laws
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference

#: the demo's robot: q0 is its record's home pose, a bent, singularity-free one
ROBOT = "iiwa"
AMPLITUDE = 0.2  # [rad]
FREQUENCY = 0.5  # [Hz]
OFFSET = 0.1  # initial regulation error [rad]


OMEGA, ZETA, INERTIA = 20.0, 1.0, 1.0  # the laws' presets [rad/s], [-], [kg m²]


def home() -> np.ndarray:
    """q0 [rad]: the home pose of the robot's record (the registry, core/robots.py)."""
    return np.array(robots.robot(ROBOT).home)


def demo_gains(model: RobotModel, law: str) -> dict[str, Any]:
    """The law's preset for (ω, ζ) = (20 rad/s, 1) around q0: gains that behave at 1 kHz
    on the iiwa (a torque law's scaled by the joint inertia at q0)."""
    return law_class(law).preset(model.B(home()), OMEGA, ZETA, INERTIA)


def sinusoid(q0: np.ndarray, amplitude: float, frequency: float) -> Callable[[float], Reference]:
    """q_d(t) = q0 + A sin(wt) with its exact first and second derivatives."""
    w = 2.0 * math.pi * frequency

    def reference(t: float) -> Reference:
        s, c = math.sin(w * t), math.cos(w * t)
        n = q0.shape[0]
        return Reference(
            q0 + amplitude * s, np.full(n, amplitude * w * c), np.full(n, -amplitude * w * w * s)
        )

    return reference


def run_case(
    model: RobotModel, law_name: str, scenario: str, duration: float, dt: float
) -> dict[str, float]:
    """Tracking figures of one law on one scenario: errors [rad], torque [Nm]."""
    law = make_law(law_name, model, demo_gains(model, law_name))
    q0 = home()
    if scenario == "regulation":
        goal = Reference.hold(q0)
        trace = simulate(model, law, lambda _t: goal, q0 - OFFSET, t_end=duration, dt=dt)
    else:
        ref = sinusoid(q0, AMPLITUDE, FREQUENCY)
        # Start on the reference (q_d(0), q̇_d(0)) so the table shows tracking, not a transient.
        trace = simulate(model, law, ref, q0, ref(0.0).dq, t_end=duration, dt=dt)
    error = trace.q_d - trace.q
    return {
        "rms": float(np.sqrt(np.mean(error**2))),
        "max": float(np.max(np.abs(error))),
        "final": float(np.max(np.abs(error[-1]))),
        "tau": float(np.max(np.abs(trace.tau))),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="jointctl-core-demo",
        description="The joint-space laws on the iiwa, integrated on the rigid-body "
        "model (no ROS, no physics engine); prints a tracking table.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per case")
    parser.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and 0 < args.duration <= 60):
        parser.error(f"--duration must be in (0, 60] s (got {args.duration})")
    if not (math.isfinite(args.dt) and 0 < args.dt <= 0.01):
        parser.error(f"--dt must be in (0, 0.01] s (got {args.dt})")

    model = RobotModel.from_urdf(robots.urdf_path(ROBOT), robots.default_joints(ROBOT))
    print(
        f"{ROBOT}, {model.n} joints, RK4 at dt = {args.dt * 1e3:g} ms, "
        f"{args.duration:g} s per case\n"
        f"regulation: start {OFFSET} rad from a stationary goal; "
        f"tracking: q0 + {AMPLITUDE} sin(2π·{FREQUENCY}·t) on every joint\n"
    )
    header = f"{'scenario':<11} {'law':<17} {'RMS e [rad]':>12} {'max |e| [rad]':>14} "
    header += f"{'final |e| [rad]':>16} {'max |τ| [Nm]':>13}"
    print(header)
    print("-" * len(header))
    start = time.perf_counter()
    laws = tracking_laws()  # a law without stiffness has no error to regulate
    for scenario in ("regulation", "tracking"):
        for law in laws:
            r = run_case(model, law, scenario, args.duration, args.dt)
            print(
                f"{scenario:<11} {law:<17} {r['rms']:>12.2e} {r['max']:>14.2e} "
                f"{r['final']:>16.2e} {r['tau']:>13.1f}"
            )
    print(f"\n{2 * len(laws)} cases in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

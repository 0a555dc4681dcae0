"""The safety layer between a control law and the actuators: torque filter, fault monitor."""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.exceptions import StateError
from jointctl_ros.core.gains import joint_vector

_dot = np.vdot
_max = np.maximum.reduce
# The per-entry searches after a failed all_finite compare NaN and Inf; numpy's warnings
# there come before the StateError that names the joint and add nothing, so they are off.
warnings.filterwarnings(
    "ignore", "(invalid value|overflow) encountered", RuntimeWarning, re.escape(__name__)
)


def all_finite(values: np.ndarray) -> bool:
    """True if no entry is NaN or Inf, decided by one dot product: a sum of squares is
    finite only if every entry is (and a BLAS dot costs less than a numpy reduction).
    False also for finite entries beyond ~1e154, whose squares overflow, so a caller that
    gets False runs the exact per-entry search (:func:`check_finite`) before refusing."""
    return math.isfinite(_dot(values, values))


def check_finite(field: str, values: np.ndarray, joint_names: Sequence[str]) -> None:
    """Raise StateError naming the first joint whose value is NaN or Inf."""
    if all_finite(values):
        return
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise StateError(f"{field} of joint {joint_names[i]!r} is not finite ({values[i]})")


class TorqueFilter:
    """Clamp, rate-limit and sanitise torque commands.

    Every torque that leaves the controller goes through :class:`TorqueFilter`: non-finite
    entries are replaced by the last safe value, then the torque is clamped to the effort
    limits and its rate of change is limited. Nothing it returns is ever NaN or Inf.

    Args:
        effort_limit: |τ_i| ≤ effort_limit_i [Nm], shape (n,), finite and > 0.
        max_torque_rate: |Δτ_i| ≤ max_torque_rate_i · Δt [Nm/s]; +inf disables it.
        max_step_dt: the Δt credited to one step is capped at this [s], so a long gap in
            the state stream (a driver restart) cannot license a large torque jump.

    The flags :attr:`clamped` and :attr:`rate_limited` describe the last :meth:`apply`;
    they are computed from that cycle's buffers when read (the diagnostics read them once
    a second), which keeps the per-cycle work to a handful of numpy calls.
    """

    def __init__(
        self,
        effort_limit: npt.ArrayLike,
        max_torque_rate: npt.ArrayLike = np.inf,
        max_step_dt: float = 0.01,
    ) -> None:
        limit = np.asarray(effort_limit, dtype=float)
        n = limit.shape[0]
        self.effort_limit = joint_vector("torque_limits", limit, n)
        self.max_torque_rate = joint_vector("max_torque_rate", max_torque_rate, n, allow_inf=True)
        if not (np.isfinite(max_step_dt) and max_step_dt > 0):
            raise ValueError(f"max_step_dt must be finite and > 0, got {max_step_dt}")
        self.max_step_dt = float(max_step_dt)
        self.n = n
        self._neg_limit = -self.effort_limit
        self._last = np.zeros(n)
        self._has_last = False
        self._step = np.zeros(n)  # rate bound per step [Nm], for Δt = self._dt_key
        self._dt_key: float | None = None
        self._lo, self._hi = np.empty(n), np.empty(n)
        self._window_ready = False  # [_lo, _hi] is the window around _last for Δt _dt_key
        self._raw_copy = np.zeros(n)
        self._raw = self._raw_copy  # the last input (non-finite entries replaced)
        self._applied = self._rate_applied = False
        self._saturated = np.zeros(n, dtype=bool)
        self._saturated_view = self._saturated.view()
        self._saturated_view.flags.writeable = False
        #: counter for diagnostics
        self.nonfinite_count = 0

    @property
    def clamped(self) -> bool:
        """True if the last command reached an effort limit on some joint."""
        return self._applied and bool(np.any(np.abs(self._raw) >= self.effort_limit))

    @property
    def rate_limited(self) -> bool:
        """True if the rate limit changed the last command."""
        clamped = np.clip(self._raw, self._neg_limit, self.effort_limit)
        return self._rate_applied and not np.array_equal(clamped, self._last)

    @property
    def saturated(self) -> np.ndarray:
        """Per joint, shape (n,), read-only: True where the last command is not its input
        (an effort limit or the rate limit changed it); all False before the first. Read
        before the caller rewrites the input's buffer (see :meth:`apply`)."""
        if self._applied:
            np.not_equal(self._raw, self._last, out=self._saturated)
        else:
            self._saturated.fill(False)
        return self._saturated_view

    @property
    def last(self) -> np.ndarray:
        """The last torque returned (a copy), zeros before the first."""
        return self._last.copy()

    def reset(self, tau: npt.ArrayLike | None = None) -> None:
        """Forget the history; the next command is rate-limited relative to ``tau``.

        With ``tau=None`` the next command is not rate-limited (only clamped).
        """
        self._window_ready = False
        if tau is None:
            self._has_last = False
            self._last.fill(0.0)
        else:
            t = np.asarray(tau, dtype=float)
            self._last[:] = np.where(np.isfinite(t), t, 0.0)
            np.clip(self._last, self._neg_limit, self.effort_limit, out=self._last)
            self._has_last = True

    def apply(self, tau: np.ndarray, dt: float, out: np.ndarray | None = None) -> np.ndarray:
        """Return the safe torque for this step [Nm], shape (n,).

        Args:
            tau: the law's torque, shape (n,). Kept by reference for :attr:`clamped` and
                :attr:`rate_limited` (no copy per cycle): a caller that reuses its buffer
                reads those flags before it writes the next torque there.
            dt: time since the previous command [s]; non-finite or negative counts as 0.
            out: where to copy the result (may alias ``tau``). Without it the result is the
                filter's own buffer, overwritten by the next call.
        """
        if not all_finite(tau):
            finite = np.isfinite(tau)
            if not finite.all():
                self.nonfinite_count += 1
                tau = np.where(finite, tau, self._last)
        last = self._last
        if out is None and tau is not last:
            self._raw = tau
        else:  # the result lands in tau's buffer: keep a copy of the input
            self._raw = self._raw_copy
            self._raw_copy[...] = tau
        # Clamping to the effort limits and then to the rate window around the last
        # command is one clamp to their intersection, which is never empty: the last
        # command lies in both (reset() clamps it into new limits). Bare ufuncs, not
        # np.clip, whose Python-level wrapper costs more than the arithmetic here.
        self._rate_applied = self._has_last
        if self._has_last:
            if dt != self._dt_key:  # Δt is constant in a steady loop (NaN never matches)
                self._set_step(dt)
                self._window_ready = False
            if not self._window_ready:
                self._window()
            lo, hi = self._lo, self._hi
        else:
            lo, hi = self._neg_limit, self.effort_limit
        np.minimum(np.maximum(tau, lo, out=last), hi, out=last)
        self._has_last = self._applied = True
        self._window_ready = False
        if out is None:
            return last
        out[...] = last
        return out

    def prepare(self) -> None:
        """Compute the next :meth:`apply`'s rate window now, for the same Δt as the last.

        For a loop that has sent its command and waits for the next state: the window
        work leaves the path from state to command. A different Δt or a reset makes the
        next apply compute it itself, so the result never depends on this call.
        """
        if self._has_last and not self._window_ready:
            self._window()

    def _set_step(self, dt: float) -> None:
        self._dt_key = dt
        step_dt = min(dt if math.isfinite(dt) and dt > 0 else 0.0, self.max_step_dt)
        if step_dt > 0:
            np.multiply(self.max_torque_rate, step_dt, out=self._step)
        else:
            # inf * 0 would be nan: a disabled limit stays disabled at Δt = 0.
            np.copyto(self._step, np.where(np.isinf(self.max_torque_rate), np.inf, 0.0))

    def _window(self) -> None:
        """[lo, hi]: the rate window around the last command, within the effort limits."""
        last, step, lo, hi = self._last, self._step, self._lo, self._hi
        np.maximum(np.subtract(last, step, out=lo), self._neg_limit, out=lo)
        np.minimum(np.add(last, step, out=hi), self.effort_limit, out=hi)
        self._window_ready = True


class TrackingMonitor:
    """Latch a fault when |q_d − q| exceeds ``max_tracking_error`` on any joint.

    The fault stays until :meth:`clear` is called (a hold request or a new trajectory).
    """

    def __init__(self, max_tracking_error: npt.ArrayLike, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self.max_error = joint_vector(
            "max_tracking_error", max_tracking_error, len(self.joint_names), allow_inf=True
        )
        # e ⊙ (1 / limit): |e_i| ≤ limit_i for all i when its squares sum to ≤ 1 (a
        # sufficient test, one dot product, the steady case); else the exact test.
        with np.errstate(divide="ignore"):
            self._inverse = np.where(np.isinf(self.max_error), 0.0, 1.0 / self.max_error)
        self._scaled = np.zeros(len(self.joint_names))
        self._excess = np.zeros(len(self.joint_names))
        self.fault = False
        self.reason = ""

    def check(self, error: np.ndarray) -> bool:
        """Update with the current error e = q_d − q [rad]; True if a fault is active.

        Non-finite errors trip the fault too.
        """
        if not self.fault:
            scaled = np.multiply(error, self._inverse, out=self._scaled)
            if not _dot(scaled, scaled) <= 1.0:  # NaN fails this too
                self._check_exactly(error)
        return self.fault

    def _check_exactly(self, error: np.ndarray) -> None:
        # max_i(|e_i| − limit_i) ≤ 0 without temporaries; a NaN propagates through every
        # step and fails the comparison.
        excess = self._excess
        np.subtract(np.abs(error, out=excess), self.max_error, out=excess)
        if not _max(excess) <= 0.0:
            i = int(np.flatnonzero(~(excess <= 0.0))[0])  # the first culprit, NaN too
            self.fault = True
            self.reason = (
                f"tracking error of joint {self.joint_names[i]!r} is {error[i]:.4g} rad, "
                f"beyond max_tracking_error {self.max_error[i]:.4g} rad"
            )

    def clear(self) -> None:
        self.fault = False
        self.reason = ""

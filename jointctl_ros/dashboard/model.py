"""What the page shows, gathered from the topics: a lock-protected model (no ROS)."""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from jointctl_ros.dashboard.buffers import PlotBuffer
from jointctl_ros.dashboard.inputs import Status


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the model; arrays are the caller's own."""

    #: bumped by every controller_state, so the page can skip unchanged frames
    version: int
    joints: tuple[str, ...]
    #: stamp of the latest controller_state [s], None before the first one
    t: float | None
    q: np.ndarray | None  # measured [rad], shape (n,)
    q_d: np.ndarray | None  # reference [rad]
    e: np.ndarray | None  # q_d − q [rad]
    tau: np.ndarray | None  # commanded [Nm]
    torque_limits: np.ndarray | None  # [Nm], shape (n,)
    status: Status | None = None
    diagnostics: Mapping[str, str] = field(default_factory=dict)
    lyapunov: float | None = None


class DashboardModel:
    """Latest values and plot histories, shared between the ROS side and the page.

    The node's callbacks write into it from the executor thread; the page reads a
    :class:`Snapshot` from its own update timer, so neither waits for the other for longer
    than one copy of a few small arrays.

    Args:
        window: plot history [s of the joint states' time].
        capacity: samples kept per plot.
    """

    def __init__(self, window: float = 10.0, capacity: int = 4096) -> None:
        self.window = window
        self.capacity = capacity
        self._lock = threading.Lock()
        self._version = 0
        self._joints: tuple[str, ...] = ()
        self._t: float | None = None
        self._q: np.ndarray | None = None
        self._q_d: np.ndarray | None = None
        self._e: np.ndarray | None = None
        self._tau: np.ndarray | None = None
        self._limits: np.ndarray | None = None
        self._status: Status | None = None
        self._diagnostics: dict[str, str] = {}
        self._lyapunov: float | None = None
        self.error = PlotBuffer(1, window, capacity)
        self.torque = PlotBuffer(1, window, capacity)  # τ_i / limit_i [-]
        self.energy = PlotBuffer(1, window, capacity)  # V [J]

    def _reshape(self, joints: Sequence[str]) -> None:
        """New joint list: new per-joint buffers (a restarted controller may differ)."""
        n = len(joints)
        self._joints = tuple(joints)
        self.error = PlotBuffer(n, self.window, self.capacity)
        self.torque = PlotBuffer(n, self.window, self.capacity)
        if self._limits is not None and len(self._limits) != n:
            self._limits = None

    def on_controller_state(
        self,
        t: float,
        joints: Sequence[str],
        q_d: npt.ArrayLike,
        q: npt.ArrayLike,
        e: npt.ArrayLike,
        tau: npt.ArrayLike,
    ) -> None:
        with self._lock:
            if tuple(joints) != self._joints:
                self._reshape(joints)
            self._t = t
            # No copies: the arrays are only read (a decoder's are read-only views).
            self._q_d, self._q = np.asarray(q_d, dtype=float), np.asarray(q, dtype=float)
            self._e, self._tau = np.asarray(e, dtype=float), np.asarray(tau, dtype=float)
            self.error.append(t, self._e)
            if self._limits is not None and len(self._tau) == len(self._limits):
                self.torque.append(t, self._tau / self._limits)
            self._version += 1

    def on_lyapunov(self, value: float) -> None:
        """V [J]; the topic has no stamp, it follows the controller_state it belongs to."""
        with self._lock:
            self._lyapunov = value
            if self._t is not None:
                self.energy.append(self._t, [value])

    def on_status(self, status: Status) -> None:
        with self._lock:
            self._status = status

    def on_diagnostics(self, values: Mapping[str, str]) -> None:
        with self._lock:
            self._diagnostics = dict(values)

    def set_torque_limits(self, limits: Sequence[float]) -> None:
        """|τ_i| limits [Nm] the torque plot is normalised by (all > 0)."""
        arr = np.array(limits, dtype=float)
        if arr.ndim != 1 or not np.all(arr > 0):
            raise ValueError(f"torque limits must be positive numbers (got {list(limits)})")
        with self._lock:
            if self._limits is None or not np.array_equal(arr, self._limits):
                self.torque.clear()
            self._limits = arr

    def snapshot(self) -> Snapshot:
        with self._lock:

            def copy(a: np.ndarray | None) -> np.ndarray | None:
                return None if a is None else a.copy()

            return Snapshot(
                version=self._version,
                joints=self._joints,
                t=self._t,
                q=copy(self._q),
                q_d=copy(self._q_d),
                e=copy(self._e),
                tau=copy(self._tau),
                torque_limits=copy(self._limits),
                status=self._status,
                diagnostics=dict(self._diagnostics),
                lyapunov=self._lyapunov,
            )

    def plots(self, max_points: int) -> dict[str, tuple[np.ndarray, ...]]:
        """Decimated copies of the three histories: ``error``, ``torque``, ``energy``."""
        with self._lock:
            return {
                "error": self.error.decimated(max_points),
                "torque": self.torque.decimated(max_points),
                "energy": self.energy.decimated(max_points),
            }

    def error_peak(self) -> float:
        """Largest |e_i| [rad] in the error plot's window, over all joints."""
        with self._lock:
            return self.error.peak_abs()

"""What one experiment run recorded from the topics, as numpy arrays (no ROS here)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Recording:
    """Arrays of shape (m, n) per stream (m samples, n joints) unless noted.

    Two streams share the simulated time base (the bridge's ``joint_states`` stamps):

    * ``joint_states``: q, q̇ and the torque the bridge applied (after its effort clamp);
    * ``~/controller_state``: the reference (q_d, q̇_d, q̈_d), the feedback the controller
      used, the error e = q_d − q, ė, and the commanded torque after the safety layer;
    * ``~/lyapunov`` (PD + gravity only): V, under the stamp of the controller_state of its
      cycle (jointctl_ros.harness.recorder.pair_lyapunov).
    """

    joint_names: tuple[str, ...]
    t: np.ndarray  # joint_states stamps [s], (m,)
    q: np.ndarray  # [rad]
    dq: np.ndarray  # [rad/s]
    tau_applied: np.ndarray  # [Nm]
    t_c: np.ndarray  # controller_state stamps [s], (k,)
    q_d: np.ndarray  # [rad]
    dq_d: np.ndarray  # [rad/s]
    ddq_d: np.ndarray  # [rad/s²]
    q_fb: np.ndarray  # feedback position the controller used [rad]
    dq_fb: np.ndarray  # [rad/s]
    e: np.ndarray  # q_d − q [rad]
    de: np.ndarray  # q̇_d − q̇ [rad/s]
    tau_cmd: np.ndarray  # commanded torque [Nm]
    t_v: np.ndarray  # stamps of the Lyapunov samples [s], (l,)
    V: np.ndarray  # Lyapunov function [J], (l,)

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def window(self, t0: float, t1: float = np.inf) -> Recording:
        """The samples with t0 ≤ stamp ≤ t1 (all three streams)."""
        s = (self.t >= t0) & (self.t <= t1)
        c = (self.t_c >= t0) & (self.t_c <= t1)
        v = (self.t_v >= t0) & (self.t_v <= t1)
        return replace(
            self,
            t=self.t[s],
            q=self.q[s],
            dq=self.dq[s],
            tau_applied=self.tau_applied[s],
            t_c=self.t_c[c],
            q_d=self.q_d[c],
            dq_d=self.dq_d[c],
            ddq_d=self.ddq_d[c],
            q_fb=self.q_fb[c],
            dq_fb=self.dq_fb[c],
            e=self.e[c],
            de=self.de[c],
            tau_cmd=self.tau_cmd[c],
            t_v=self.t_v[v],
            V=self.V[v],
        )

    def gaps(self, period: float) -> int:
        """Number of controller_state samples missing for a stream at ``period`` [s]."""
        if self.t_c.size < 2:
            return 0
        steps = np.rint(np.diff(self.t_c) / period).astype(int)
        return int(np.sum(np.maximum(steps - 1, 0)))

    def lyapunov_lost(self, edge: int = 3) -> int:
        """controller_state samples without their ~/lyapunov value (0 when the law
        publishes none), but for ``edge`` samples at each end of the recording: there the
        two streams' readers started and stopped at slightly different moments."""
        if self.V.size == 0:
            return 0
        inner = self.t_c[edge : max(self.t_c.size - edge, edge)]
        return int(np.count_nonzero(~np.isin(inner, self.t_v)))

    @classmethod
    def empty(cls, joint_names: tuple[str, ...]) -> Recording:
        n = len(joint_names)
        z1, zn = np.zeros(0), np.zeros((0, n))
        return cls(joint_names, z1, zn, zn, zn, z1, zn, zn, zn, zn, zn, zn, zn, zn, z1, z1)

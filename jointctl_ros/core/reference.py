"""The desired motion handed to a control law: q_d, q̇_d, q̈_d."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(slots=True)
class Reference:
    """Desired joint motion at one instant, arrays of shape (n,).

    Attributes:
        q: desired position q_d [rad] or [m].
        dq: desired velocity q̇_d [rad/s].
        ddq: desired acceleration q̈_d [rad/s²].

    The arrays are mutable on purpose: the trajectory sampler writes into one Reference
    per control cycle instead of allocating a new one.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    @classmethod
    def hold(cls, q: npt.ArrayLike) -> Reference:
        """A stationary reference at ``q`` (q̇_d = q̈_d = 0)."""
        q_arr = np.array(q, dtype=float)
        return cls(q_arr, np.zeros_like(q_arr), np.zeros_like(q_arr))

    @classmethod
    def zeros(cls, n: int) -> Reference:
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))

    @classmethod
    def contiguous(cls, n: int) -> tuple[Reference, np.ndarray]:
        """A zero reference whose q_d, q̇_d, q̈_d are views of one buffer; returns both.

        ``buffer[: 2 * n]`` is [q_d; q̇_d]: one ufunc gives both tracking errors.
        """
        buffer = np.zeros(3 * n)
        return cls(buffer[:n], buffer[n : 2 * n], buffer[2 * n :]), buffer

    def copy(self) -> Reference:
        return Reference(self.q.copy(), self.dq.copy(), self.ddq.copy())

"""The one interface every control law implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy import add, multiply, subtract

from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference


class ControlLaw(ABC):
    """τ = law(q, q̇, q_d, q̇_d, q̈_d) for one robot model.

    Subclasses set :attr:`name`, :attr:`label`, :attr:`color`, :attr:`parameters` (the
    gain names, each with its default and a description that states its rule) and
    :attr:`preset_rule`, and implement :meth:`preset`, :meth:`_set_gains`, :meth:`gains`
    and :meth:`_torque`; :meth:`compute_into` weighs the errors for them.

    ``gravity_compensated_by_driver``: real Franka and KUKA drivers add g(q) themselves;
    then the law leaves g(q) out of τ.
    """

    name: ClassVar[str]
    #: the law's place in ``LAWS`` (menus, tables, the experiments' order), lowest first
    order: ClassVar[int]
    #: how plots, tables' notes and the dashboard name the law, e.g. "PD + gravity"
    label: ClassVar[str]
    #: the law's colour in plots and on the dashboard, "#rrggbb"
    color: ClassVar[str]
    #: how :meth:`preset` chooses the gains, for the experiments' notes; ``{inertia}`` is
    #: replaced by the preset's inertia
    preset_rule: ClassVar[str]
    #: [G_P; G_D], shape (2n,): the gains that scale [e; ė], set by ``_set_gains``
    _gain_rows: np.ndarray
    #: gain name -> (default, description with unit and rule); the node declares them as
    #: ``<name>.<gain>``.
    parameters: ClassVar[Mapping[str, tuple[float, str]]]
    #: the gains that set the error's stiffness and its damping (the discrete stability
    #: check names them): e.g. "kp" and "kd"; None for a law with no stiffness
    stiffness_gain: ClassVar[str | None]
    damping_gain: ClassVar[str]
    #: whether the law holds the arm on the reference (a stiffness on q_d − q). A law
    #: that does not (hand guiding) takes no trajectory, has no tracking error to watch
    #: and no (ω, ζ) to compare in the experiments.
    tracks_reference: ClassVar[bool] = True

    def __init__(
        self,
        model: RobotModel,
        gains: Mapping[str, Any],
        gravity_compensated_by_driver: bool = False,
    ) -> None:
        self.model = model
        self.n = model.n
        self.gravity_compensated_by_driver = gravity_compensated_by_driver
        self._set_gains(gains)
        # Scratch space reused every cycle (the hot path allocates nothing). The position
        # and velocity errors are the two halves of one flat array so that one ufunc
        # scales both by their gains: on 7-element arrays a numpy call costs far more than
        # its arithmetic, so fewer calls is what makes a law cheap (bench/law_compute.py).
        # Flat, not (2, n): a 2-D ufunc costs almost as much as two 1-D ones.
        self._err = np.zeros(2 * self.n)
        self._e, self._de = self._err[: self.n], self._err[self.n :]
        self._y = np.zeros(self.n)

    @property
    def gravity_compensated_by_driver(self) -> bool:
        return self._gravity_by_driver

    @gravity_compensated_by_driver.setter
    def gravity_compensated_by_driver(self, value: bool) -> None:
        self._gravity_by_driver = bool(value)
        # Bound once here, not looked up per cycle.
        self._rnea = self.model.rnea_function(gravity=not self._gravity_by_driver)
        self._gravity = self.model.gravity_function()

    @classmethod
    @abstractmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        """Gains that give every joint's error ë + 2ζω ė + ω² e = 0 around q0, by gain name.

        Args:
            B_q0: mass matrix at q0, shape (n, n), for a law whose gains act on torque.
            omega: natural frequency [rad/s].
            zeta: damping ratio [-].
            inertia: desired joint inertia [kg m²], for a law that takes one.
        """

    @classmethod
    def defaults(cls) -> dict[str, float]:
        """The default of every gain, by gain name."""
        return {gain: default for gain, (default, _doc) in cls.parameters.items()}

    @abstractmethod
    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        """Validate and store the gains; raise ConfigError naming the bad one."""

    @abstractmethod
    def gains(self) -> dict[str, np.ndarray]:
        """The gains in force, by name, each of shape (n,)."""

    def error_rates(self, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness k [1/s²] and damping d [1/s] of each joint's error, ë + d ė + k e = 0,
        on a decoupled joint of inertia ``inertia`` (shape (n,)): G_P / B_ii and G_D / B_ii
        for a law whose gains act on torque."""
        n = self.n
        return self._gain_rows[:n] / inertia, self._gain_rows[n:] / inertia

    def compute_into(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ref: Reference,
        out: np.ndarray,
        errors: np.ndarray | None = None,
    ) -> np.ndarray:
        """Write τ [Nm] (shape (n,)) into ``out`` and return it.

        ``errors``: [q_d − q; q̇_d − q̇], shape (2n,), when the caller has computed them
        already (the controller has, for its tracking monitor); else computed here.
        """
        if errors is None:
            errors = self._errors_of(q, dq, ref)
        multiply(errors, self._gain_rows, self._err)  # [G_P e; G_D ė], one ufunc
        return self._torque(q, dq, ref, out)

    @abstractmethod
    def _torque(self, q: np.ndarray, dq: np.ndarray, ref: Reference, out: np.ndarray) -> np.ndarray:
        """τ into ``out`` from q, q̇, the reference and the weighted errors in ``_e``
        (G_P e) and ``_de`` (G_D ė); returns ``out``. Written out in each law, without
        helper calls: every call costs the loop more than the arithmetic of 7 joints."""

    def compute(self, q: np.ndarray, dq: np.ndarray, ref: Reference) -> np.ndarray:
        """τ [Nm], shape (n,), for measured q [rad], q̇ [rad/s] and the reference."""
        return self.compute_into(
            np.asarray(q, dtype=float), np.asarray(dq, dtype=float), ref, np.empty(self.n)
        )

    def _param(self, gain: str) -> str:
        return f"{self.name}.{gain}"

    def _errors_of(self, q: np.ndarray, dq: np.ndarray, ref: Reference) -> np.ndarray:
        """[q_d − q; q̇_d − q̇] in ``_err``, for a caller that did not give them."""
        subtract(ref.q, q, self._e)
        subtract(ref.dq, dq, self._de)
        return self._err


class AccelerationLaw(ControlLaw):
    """τ = B(q) y + C(q, q̇) q̇ + g(q) = RNEA(q, q̇, y) with y = q̈_d + G_P e + G_D ė.

    Inverse dynamics and impedance control are both this law with other gains (docs/theory.md,
    item 5): a subclass only validates its gains into ``_gain_rows`` = [G_P; G_D].
    """

    def error_rates(self, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G_P and G_D themselves: the law multiplies them by B(q), which cancels the
        inertia (exact model)."""
        n = self.n
        return self._gain_rows[:n].copy(), self._gain_rows[n:].copy()

    def _torque(self, q: np.ndarray, dq: np.ndarray, ref: Reference, out: np.ndarray) -> np.ndarray:
        y = self._y
        add(self._e, self._de, y)
        add(y, ref.ddq, y)
        return self._rnea(q, dq, y, out)

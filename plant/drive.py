"""The inverter-driven plants' shared loop: an induction machine behind an inverter.

:class:`InverterDrivePlant` is the template of :class:`steer_sil.plant.eps.EpsPlant`
and :class:`steer_sil.plant.ebus.EbusPlant` (python-can's ``BusABC`` pattern: the
loop is written once, a plant fills in what differs). Both latch the ECU's motor
command in an :class:`steer_sil.plant.inverter.CommandLatch` (zero-order hold, the
overcurrent trip), advance one tick with the generated RK4 kernel or the Radau
reference, and read their intermediate values back after the tick. What a plant
gives:

``_readable``
    Its readable right-hand side ``f(t, x, cmd, input, constants) -> (dxdt, aux)``
    (a ``staticmethod``), used by Radau and for the intermediate values.
``_input()``
    What the right-hand side takes besides the state (the hand's reference, the
    driver's torque).
``_cmd()``
    The held command tuple of the tick.
``_PSI_QS``
    The index of the stator q flux in the state (where the latch re-expresses the
    electrical state in a new field frame).
``_aux_type``
    The named tuple of its intermediate values (``i_qs`` and ``i_ds`` among them).

and, in ``__post_init__``, its constants ``_c`` and its compiled ``_kernel``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from steer_sil.plant import induction_machine as im
from steer_sil.plant import inverter as inv
from steer_sil.plant.integrate import radau_tick
from steer_sil.plant.kernel import KernelFunctions

__all__ = ["DriveCommand", "EpsSensors", "InverterDrivePlant", "drive_rhs"]


def drive_rhs(
    psi: tuple[float, float, float, float],
    zq: float,
    zd: float,
    ids_ref: float,
    iqs_ref: float,
    omega: float,
    omega_r: float,
    enabled: bool,
    m: im.MachineParams,
    gains: inv.PiGains,
    u_max: float,
) -> tuple[tuple[float, float, float, float], float, float, float,
           tuple[float, float, float, float], float, float, bool]:
    """Machine (eqs 13–16) behind the current regulators (:func:`steer_sil.plant.inverter.voltage`).

    The readable form of :data:`steer_sil.plant.inverter.DRIVE_BODY`, which the plants'
    readable right-hand sides share.

    Parameters
    ----------
    psi : tuple of float
        Flux linkages ``(Ψ_qs, Ψ_ds, Ψ_qr, Ψ_dr)`` in the field frame (Wb).
    zq, zd : float
        The regulators' integrator states (V).
    ids_ref, iqs_ref : float
        Held current references i*_ds, i*_qs (A).
    omega : float
        Held frame speed ω*_e, electrical (rad/s).
    omega_r : float
        Rotor speed, electrical (rad/s).
    enabled : bool
        Bridge on; off, the stator is open: i_s = 0, the rotor flux decays through
        r'_r, Ψ_s = (L_m/L_r) Ψ_r, the integrators bleed off, no torque.
    m : MachineParams
        The machine.
    gains : PiGains
        The current regulators' gains.
    u_max : float
        Voltage limit |u_s| (V).

    Returns
    -------
    tuple
        ``(dΨ, dz_q, dz_d, m_E, (i_qs, i_ds, i_qr, i_dr), u_q, u_d, limited)``.
    """
    psi_qs, psi_ds, psi_qr, psi_dr = psi
    if enabled:
        i_qs, i_ds, i_qr, i_dr = im.currents(psi_qs, psi_ds, psi_qr, psi_dr, m)
        u_q, u_d, dzq, dzd, limited = inv.voltage(
            iqs_ref - i_qs, ids_ref - i_ds, zq, zd, i_qs, i_ds, omega, gains, u_max
        )
        d_psi = im.derivative(psi, u_q, u_d, omega, omega_r, m)
        m_e = im.torque(psi_qr, psi_dr, i_qr, i_dr, m.pole_pairs)
    else:
        # open stator (switches off, diodes blocking once the current is zero)
        inv_lr = 1.0 / m.L_r_H
        i_qs = i_ds = 0.0
        i_qr = psi_qr * inv_lr
        i_dr = psi_dr * inv_lr
        slip = omega - omega_r
        dqr = -slip * psi_dr - m.R_r_ohm * i_qr
        ddr = slip * psi_qr - m.R_r_ohm * i_dr
        k = m.L_m_H * inv_lr
        d_psi = (k * dqr, k * ddr, dqr, ddr)
        u_q = u_d = 0.0
        dzq = -zq * 1e3
        dzd = -zd * 1e3
        limited = False
        m_e = 0.0
    return d_psi, dzq, dzd, m_e, (i_qs, i_ds, i_qr, i_dr), u_q, u_d, limited


@dataclass(frozen=True, slots=True)
class EpsSensors:
    """What an inverter-driven plant's sensor nodes measure at a tick (SI units)."""

    hand_torque_Nm: float
    rotor_speed_rad_s: float
    rotor_angle_rad: float
    inverter_state: int
    ids_A: float
    iqs_A: float
    dc_voltage_V: float
    inverter_fault_bits: int
    vehicle_speed_kph: float
    steering_wheel_angle_deg: float


class DriveCommand(Protocol):
    """The motor command an inverter-driven plant latches (``EpsCommand``)."""

    @property
    def ids_ref_A(self) -> float: ...
    @property
    def iqs_ref_A(self) -> float: ...
    @property
    def field_angle_rad(self) -> float: ...
    @property
    def field_speed_rad_s(self) -> float: ...
    @property
    def enable(self) -> bool: ...


class InverterDrivePlant:
    """The shared inputs, integration step and inverter outputs (see the module docstring).

    A subclass is a dataclass with the fields ``params`` (with ``machine`` and
    ``inverter``), ``dt_s``, ``substeps``, ``solver``, ``t_s``, ``x``, ``drive`` and
    ``_aux``.
    """

    _PSI_QS: ClassVar[int]
    _readable: ClassVar[Callable[..., tuple[list[float], Any]]]
    _aux_type: ClassVar[Any]

    params: Any
    dt_s: float
    substeps: int
    solver: str
    t_s: float
    x: list[float]
    drive: inv.CommandLatch
    _aux: Any
    _c: Any
    _kernel: KernelFunctions
    _f: Callable[[float, Sequence[float], Sequence[Any]], list[float]]
    _tick: Callable[[float, float, int, Sequence[float], Sequence[Any]], list[float]]

    def _input(self) -> Any:
        raise NotImplementedError

    def _cmd(self) -> Any:
        raise NotImplementedError

    @property
    def rotor_speed_rad_s(self) -> float:
        """Rotor speed, mechanical (rad/s)."""
        raise NotImplementedError

    @property
    def rotor_angle_rad(self) -> float:
        """Rotor angle, mechanical (rad)."""
        raise NotImplementedError

    def _speed_kph(self) -> float:
        """The vehicle speed the gateway reports (km/h)."""
        raise NotImplementedError

    def _steering_wheel_angle_rad(self) -> float:
        """The steering-wheel angle the gateway reports (rad)."""
        raise NotImplementedError

    def sensors(self) -> EpsSensors:
        """Sensor values at the current tick."""
        aux = self._aux
        assert aux is not None
        bits = self.fault_bits | (0x10 if aux.limited else 0)
        return EpsSensors(
            hand_torque_Nm=aux.hand_torque,
            rotor_speed_rad_s=self.rotor_speed_rad_s,
            rotor_angle_rad=self.rotor_angle_rad,
            inverter_state=self.inverter_state,
            ids_A=aux.i_ds,
            iqs_A=aux.i_qs,
            dc_voltage_V=self.params.inverter.dc_voltage_V,
            inverter_fault_bits=bits,
            vehicle_speed_kph=self._speed_kph(),
            steering_wheel_angle_deg=math.degrees(self._steering_wheel_angle_rad()),
        )

    def _drive_truth(self) -> dict[str, Any]:
        """The machine's and the inverter's plant-truth columns at the current tick.

        The same in every inverter-driven plant's truth record (its other columns
        are the plant's own): air-gap torque (N·m), field-frame currents (A) and
        voltages (V), rotor flux (Wb), the held command and the bridge's state.
        """
        aux = self._aux
        h = self.drive
        k = self._PSI_QS
        return dict(
            air_gap_torque_Nm=aux.m_E,
            i_qs_A=aux.i_qs,
            i_ds_A=aux.i_ds,
            i_qr_A=aux.i_qr,
            i_dr_A=aux.i_dr,
            rotor_flux_Wb=math.hypot(self.x[k + 2], self.x[k + 3]),
            u_qs_V=aux.u_q,
            u_ds_V=aux.u_d,
            voltage_limited=int(aux.limited),
            ids_ref_A=h.ids,
            iqs_ref_A=h.iqs,
            field_speed_rad_s=h.omega,
            inverter_state=self.inverter_state,
            inverter_fault_bits=self.fault_bits,
        )

    def _check_loop_settings(self) -> None:
        """``dt_s``, ``solver`` and ``substeps`` valid (errors name the plant class)."""
        name = type(self).__name__
        if not (self.dt_s > 0.0 and math.isfinite(self.dt_s)):
            raise ValueError(f"{name}.dt_s must be > 0 s, got {self.dt_s!r}")
        if self.solver not in ("rk4", "radau"):
            raise ValueError(f"{name}.solver must be 'rk4' or 'radau', got {self.solver!r}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 1000):
            raise ValueError(
                f"{name}.substeps must be an integer in 1..1000, got {self.substeps!r}"
            )

    def _start(self, kernel: KernelFunctions) -> None:
        """Take the compiled kernel and the inverter's reset time; the first intermediates."""
        self._kernel = kernel
        self._f = kernel.rhs
        self._tick = kernel.tick
        self.drive.trip_reset_s = self.params.inverter.trip_reset_s
        self._aux = self._aux_at(self.x, self._cmd())

    # -- inputs ---------------------------------------------------------------
    def apply_command(self, cmd: DriveCommand | None, *, fault_bits: int = 0) -> None:
        """Latch a motor command for the following tick(s) (zero-order hold).

        ``None`` (command timeout or invalid frames) or ``enable=False`` switches the
        bridge off; a new field angle re-expresses the electrical state in the new
        frame; ``fault_bits`` are the inverter's receive-side fault flags
        (``INV_Status.InverterFault``) to report. An overcurrent trip
        (|i_s| > ``overcurrent_A``) opens the bridge and is latched
        (:class:`steer_sil.plant.inverter.CommandLatch`).
        """
        self.drive.apply(
            self.x, self._PSI_QS, self.params.machine,
            None if cmd is None else (
                cmd.ids_ref_A, cmd.iqs_ref_A, cmd.field_angle_rad, cmd.field_speed_rad_s,
                cmd.enable,
            ),
            fault_bits,
        )

    @property
    def field_angle_rad(self) -> float:
        """Field angle of the inverter's frame, electrical, [0, 2π) (rad)."""
        return self.drive.field_angle_rad

    @property
    def inverter_state(self) -> int:
        """:class:`steer_sil.plant.inverter.InverterState` of the bridge."""
        return self.drive.state

    @property
    def fault_bits(self) -> int:
        """Inverter fault flags (``INV_Status.InverterFault``)."""
        return self.drive.fault_bits

    @fault_bits.setter
    def fault_bits(self, value: int) -> None:
        self.drive.fault_bits = value

    # -- integration ------------------------------------------------------------
    def _evaluate(self) -> tuple[list[float], Any]:
        """The readable right-hand side and intermediate values at the current tick."""
        return type(self)._readable(self.t_s, self.x, self._cmd(), self._input(), self._c)

    def _aux_at(self, x: list[float], cmd: Any) -> Any:
        """Intermediate values at ``(t_s, x)``: readable with Radau, generated with RK4."""
        if self.solver == "radau":
            return type(self)._readable(self.t_s, x, cmd, self._input(), self._c)[1]
        return self._aux_type._make(self._kernel.aux(self.t_s, x, cmd))

    def _advance(self, cmd: Any) -> list[float]:
        """The state after one tick with ``cmd`` held (RK4 substeps or Radau)."""
        if self.solver == "radau":
            return self._radau(cmd)
        return self._tick(self.t_s, self.dt_s / self.substeps, self.substeps, self.x, cmd)

    def _radau(self, cmd: Any) -> list[float]:
        c = self._c
        ref = self._input()
        readable = type(self)._readable

        def f(t: float, y: Sequence[float]) -> list[float]:
            return readable(t, y, cmd, ref, c)[0]

        return radau_tick(f, self.t_s, self.dt_s, self.x)

    def _end_tick(self, x: list[float], cmd: Any) -> None:
        """Advance time (exactly, no accumulation of substeps), take ``x``, run the latch."""
        self.t_s = self.t_s + self.dt_s
        self.x = x
        self._aux = aux = self._aux_at(x, cmd)
        self.drive.end_tick(
            self.x, self._PSI_QS, self.params.machine, self.dt_s,
            math.hypot(aux.i_qs, aux.i_ds), self.params.inverter.overcurrent_A,
        )

"""Tests of the dc-column example package (run them where it is installed)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from steer_sil_dc_column.model import (
    ColumnParams,
    Inputs,
    PlantParams,
    State,
    derivatives,
    rk4_step,
)
from steer_sil_dc_column.system import SYSTEM

from steer_sil.extend import available_systems, get_system


def _rk4(x0: State, u: Inputs, t_end: float, h: float, p: PlantParams) -> State:
    x = x0
    for j in range(round(t_end / h)):
        x = rk4_step(j * h, x, u, h, p)
    return x


def test_rk4_matches_radau() -> None:
    """0.3 s with 30 A commanded against the bore torque: RK4 at 0.1 ms vs Radau."""
    p = PlantParams()
    u = Inputs(0.3, 0.0, 30.0, True)
    x0 = State(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ref = solve_ivp(lambda t, x: list(derivatives(t, State(*x), u, p)), (0.0, 0.3), list(x0),
                    method="Radau", rtol=1e-9, atol=1e-9)
    x = _rk4(x0, u, 0.3, 1e-4, p)
    assert np.allclose(x, ref.y[:, -1], rtol=1e-5, atol=1e-6)
    assert x.current_A == pytest.approx(30.0, abs=0.05)  # the current loop settled


def test_a_perturbed_parameter_changes_the_result() -> None:
    p = PlantParams()
    stiff = dataclasses.replace(p, column=dataclasses.replace(ColumnParams(),
                                                              load_stiffness_Nm_rad=30.0))
    u = Inputs(0.3, 0.0, 30.0, True)
    x0 = State(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    a, b = _rk4(x0, u, 0.3, 1e-4, p), _rk4(x0, u, 0.3, 1e-4, stiff)
    assert abs(a.column_angle_rad - b.column_angle_rad) > 1e-3


def test_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match=r"ColumnParams.torsion_bar_Nm_rad must be > 0, got -1.0"):
        ColumnParams(torsion_bar_Nm_rad=-1.0)


def test_the_entry_point_registers_the_system() -> None:
    assert available_systems()["dc-column"] == "steer-sil-dc-column"
    assert get_system("dc-column") is SYSTEM
    assert "dc-column-sine" in SYSTEM.scenarios()


def test_bundled_scenario_passes(sil) -> None:  # the sil fixture of steer-sil's pytest plugin
    result = sil("dc-column-sine", duration_s=2.0)
    assert result.passed, result.reason
    assert result.criteria["assist_tracking"].value < 0.05
    assert 1.0 <= result.criteria["hand_torque_peak"].value <= 5.0


def test_without_assist_the_driver_works_harder(sil) -> None:
    assisted = sil("dc-column-sine", duration_s=2.0)
    manual = sil("dc-column-sine", duration_s=2.0, **{"ecu.assist": False,
                                                      "criteria.hand_torque_in_calibration_range":
                                                      False})
    assert manual.metrics["hand_torque_peak_Nm"] > 3 * assisted.metrics["hand_torque_peak_Nm"]

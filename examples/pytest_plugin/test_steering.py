"""User tests with steer-sil's pytest plugin: the ``sil`` fixture.

With steer-sil installed, pytest finds the fixture by itself (entry point
``pytest11``): no import, no conftest. Run them with::

    pytest examples/pytest_plugin

Each ``sil(...)`` call runs a scenario in lockstep (in-process by default,
``--sil-bus udp_multicast`` for separate processes) with its run folder under
the test's ``tmp_path`` and returns a ``steer_sil.RunResult``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import steer_sil
from steer_sil.extend import load_ecu_class

# the user ECU of examples/user_ecu, loaded from its file (it is not installed)
_FILE = Path(__file__).resolve().parents[1] / "user_ecu" / "p_lead_ecu.py"
MyEcu = load_ecu_class(f"{_FILE}:PLeadAssistEcu")
AssistParams = load_ecu_class(f"{_FILE}:AssistParams")


class SoftEcu(MyEcu):
    """Less assist (K_a = 10 instead of 14). At module level, so that
    ``--sil-bus udp_multicast`` can run it as a separate ECU process."""

    def __init__(self, scenario, codec):
        super().__init__(scenario, codec, params=AssistParams(assist_gain=10.0))


class FirmEcu(MyEcu):
    """More assist (K_a = 18)."""

    def __init__(self, scenario, codec):
        super().__init__(scenario, codec, params=AssistParams(assist_gain=18.0))


def test_my_ecu_passes_the_standstill_criteria(sil):
    result = sil("eps-standstill-sine", ecu_class=MyEcu, duration_s=2.0)
    assert result.passed, result.reason
    assert result.criteria["torque_tracking"].value < 0.03


def test_my_ecu_keeps_the_hand_torque_below_the_bundled_limit(sil):
    result = sil("eps-standstill-sine", ecu_class=MyEcu, duration_s=2.0)
    _t, hand_torque = result.signal("TAS_Torque", "HandTorque")
    assert np.nanmax(np.abs(hand_torque)) < 4.5
    assert result.truth["rotor_flux_Wb"][-1] == pytest.approx(0.02, rel=0.05)


def test_more_assist_means_less_hand_torque(sil):
    peaks = {cls.__name__: sil("eps-standstill-sine", ecu_class=cls, duration_s=1.5)
             .metrics["hand_torque_peak_Nm"] for cls in (SoftEcu, MyEcu, FirmEcu)}
    assert peaks["SoftEcu"] > peaks["PLeadAssistEcu"] > peaks["FirmEcu"], peaks


def test_a_scenario_built_in_code(sil):
    scen = steer_sil.scenario({
        "scenario": {"name": "slow-small-sine", "system": "eps", "duration_s": 2.0},
        "driver": {"kind": "sine", "amplitude_deg": 90.0, "frequency_hz": 0.5,
                   "start_s": 0.5, "fade_in_s": 0.5},
        "criteria": {"hand_torque_in_calibration_range": False},
    })
    result = sil(scen, {"driver.amplitude_deg": 60.0})
    assert result.passed, result.reason
    assert result.scenario.data["driver"]["amplitude_deg"] == 60.0

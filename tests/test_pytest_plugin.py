"""The pytest plugin (issue 8 item 7): the ``sil`` fixture, tested with ``pytester``."""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

pytest_plugins = ["pytester"]


def _plugin_args() -> list[str]:
    """``-p`` for the plugin unless the installed distribution's entry point loads it."""
    eps = metadata.entry_points(group="pytest11")
    if any(ep.value == "steer_sil.harness.pytest_plugin" for ep in eps):
        return []
    return ["-p", "steer_sil.harness.pytest_plugin"]


def test_entry_point_is_declared() -> None:
    data = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert data["project"]["entry-points"]["pytest11"] == {
        "steer_sil": "steer_sil.harness.pytest_plugin"}


def test_sil_fixture_runs_under_tmp_path(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user="""
        def test_standstill(sil, tmp_path):
            result = sil("eps-standstill-sine", duration_s=1.5)
            assert result.passed, result.reason
            assert result.run_dir == tmp_path / "sil-1-eps-standstill-sine"
            assert result.summary["mode"] == "lockstep"
            assert result.summary["bus"].startswith("virtual")
            second = sil({"scenario": {"name": "tiny one", "system": "eps",
                                       "duration_s": 0.1},
                          "criteria": {"hand_torque_in_calibration_range": False}})
            assert second.run_dir == tmp_path / "sil-2-tiny_one"
    """)
    res = pytester.runpytest(*_plugin_args(), "-p", "no:cacheprovider")
    res.assert_outcomes(passed=1)


def test_failed_test_reports_its_runs(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user="""
        def test_too_strict(sil):
            result = sil("eps-standstill-sine", duration_s=1.5,
                         **{"criteria.torque_tracking_rms_max": 0.0001})
            assert result.passed, result.reason
    """)
    res = pytester.runpytest(*_plugin_args(), "-p", "no:cacheprovider")
    res.assert_outcomes(failed=1)
    res.stdout.fnmatch_lines([
        "*steer-sil runs*",
        "eps-standstill-sine: FAILED (failed: torque_tracking): failed: torque_tracking",
        "*sil-1-eps-standstill-sine",
    ])


def test_sil_bus_option_sets_the_default_bus(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user="""
        def test_bus(sil):
            r = sil("eps-standstill-sine", duration_s=0.1,
                    **{"criteria.hand_torque_in_calibration_range": False})
            assert r.summary["bus"] == "virtual:other-channel", r.summary["bus"]
    """)
    res = pytester.runpytest(*_plugin_args(), "-p", "no:cacheprovider",
                             "--sil-bus", "virtual:other-channel")
    res.assert_outcomes(passed=1)
    assert "--sil-bus" in "\n".join(
        pytester.runpytest(*_plugin_args(), "--help").stdout.lines)


def test_sil_gives_a_uds_client_on_the_runs_bus(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user="""
        import pytest
        from udsoncan.exceptions import NegativeResponseException

        def test_uds(sil):
            def tester(uds):
                part = uds.read_data_by_identifier(0xF187).service_data.values[0xF187]
                cal = uds.read_data_by_identifier(0xF1A0).service_data.values[0xF1A0]
                uds.clear_dtc(0xFFFFFF)
                dtcs = uds.get_dtc_by_status_mask(0x08).service_data.dtcs
                with pytest.raises(NegativeResponseException) as e:
                    uds.routine_control(0x0201, 1)  # default session: refused
                return part, cal, [d.id for d in dtcs], e.value.response.code

            result = sil("eps-standstill-sine", duration_s=1.5, uds=tester)
            assert result.passed, result.reason
            assert result.tester == ("SSIL-EPS", "eps", [], 0x7F)
            assert result.summary["bus"].startswith("virtual:sil-")
            assert result.summary["nodes"]["ecu"]["diag"]["requests"] >= 5

        def test_tester_error(sil):
            def tester(uds):
                raise KeyError("in the tester")

            with pytest.raises(KeyError, match="in the tester"):
                sil("eps-standstill-sine", duration_s=1.5, uds=tester)
    """)
    res = pytester.runpytest(*_plugin_args(), "-p", "no:cacheprovider", "-n", "0")
    res.assert_outcomes(passed=2)

"""The torque-tracking metric (harness/systems/tracking.py) and the registries' loader
(harness/registry.py) on small hand-checked cases."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from steer_sil.extend import no_tracking, torque_tracking_error
from steer_sil.harness.registry import entry_points, load_target


def test_tracking_compares_the_samples_inside_the_truth() -> None:
    t_truth = np.array([0.0, 1.0, 2.0])
    actual = np.array([0.0, 1.0, 2.0])
    out = torque_tracking_error(np.array([0.5, 1.5, 3.0]), np.array([0.5, 1.0, 9.0]),
                                t_truth, actual)
    assert list(out) == ["samples", "rms_error_Nm", "max_abs_error_Nm", "peak_ref_Nm",
                         "rms_error_of_peak"]
    assert out["samples"] == 2
    assert out["rms_error_Nm"] == pytest.approx(math.sqrt(0.125))
    assert out["max_abs_error_Nm"] == pytest.approx(0.5)
    assert out["peak_ref_Nm"] == 1.0
    assert out["rms_error_of_peak"] == pytest.approx(math.sqrt(0.125))


def test_tracking_without_a_sample_inside_says_so() -> None:
    out = torque_tracking_error(np.array([5.0]), np.array([1.0]), np.array([0.0, 1.0]),
                                np.array([0.0, 0.0]))
    assert out == no_tracking("no assisted sample inside the plant truth")
    assert out["samples"] == 0 and out["rms_error_of_peak"] is None


def test_a_zero_peak_has_no_relative_error() -> None:
    out = torque_tracking_error(np.array([0.5]), np.array([0.0]), np.array([0.0, 1.0]),
                                np.array([0.0, 0.0]))
    assert out["rms_error_Nm"] == 0.0 and out["rms_error_of_peak"] is None


def test_a_target_names_a_module_attribute_dotted_or_not() -> None:
    assert load_target("math:pi") == math.pi
    assert load_target("collections:OrderedDict.fromkeys") == collections.OrderedDict.fromkeys
    with pytest.raises(ImportError):
        load_target("steer_sil_no_such_module:x")
    with pytest.raises(AttributeError):
        load_target("math:no_such_name")


def test_an_unknown_entry_point_group_is_empty() -> None:
    assert entry_points("steer_sil.no-such-group") == {}

"""The commands' one-value texts (harness/cli/commands/_format.py)."""

from __future__ import annotations

import doctest

import steer_sil.harness.cli.commands._format as fmt_module
from steer_sil.harness.cli.commands._format import fmt, fmt_json


def test_doctests() -> None:
    assert doctest.testmod(fmt_module).failed == 0


def test_a_list_keeps_the_scalar_rule_for_its_elements() -> None:
    assert fmt([True, 0.5, "a"]) == "[True, 0.5, a]"
    assert fmt_json([True, 0.5, "a", None]) == "[true, 0.5, a, n/a]"

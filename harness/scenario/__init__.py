"""Scenarios: the TOML description of a run, its loader and its key reference."""

from steer_sil.harness._deprecated import forward

_OLD_NAMES = {
    "FaultSpec": "steer_sil.harness.scenario.model",
    "Scenario": "steer_sil.harness.scenario.model",
    "ScenarioError": "steer_sil.harness.scenario.model",
    "build_table": "steer_sil.harness.scenario.model",
    "bundled_scenarios": "steer_sil.harness.scenario.model",
    "check": "steer_sil.harness.scenario.model",
    "load_scenario": "steer_sil.harness.scenario.model",
    "scenario_from_dict": "steer_sil.harness.scenario.model",
}
"""Names the module of this name exported before it became a package (they warn)."""

__getattr__ = forward(__name__, _OLD_NAMES)

"""Scenarios brought by a registered system (its optional ``scenarios()``), issue 8 item 6."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from steer_sil.harness import systems
from steer_sil.harness.cli.main import main
from steer_sil.harness.scenario.model import ScenarioError, load_scenario, system_scenarios

NAME = "eps-with-files"


class _EpsWithScenarios:
    """The eps system under another name, bringing scenario files of its own."""

    def __init__(self, files: Mapping[str, Path]) -> None:
        self._base = systems.get("eps")
        self._files = dict(files)
        self.name = NAME

    def scenarios(self) -> Mapping[str, Path]:
        return self._files

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._base, attr)


@pytest.fixture
def extra_system(tmp_path: Path) -> Iterator[Path]:
    text = (f'[scenario]\nname = "extra-sine"\nsystem = "{NAME}"\nduration_s = 1.0\n'
            'description = "brought by a system"\n\n[ecu]\nclass = "ecus/e.py:Ecu"\n')
    path = tmp_path / "pkg" / "extra-sine.toml"
    path.parent.mkdir()
    path.write_text(text)
    systems.register(_EpsWithScenarios({"extra-sine": path}))  # type: ignore[arg-type]
    try:
        yield path
    finally:
        systems._registered.pop(NAME, None)


def test_an_unknown_name_is_looked_up_among_the_systems_scenarios(extra_system: Path) -> None:
    assert system_scenarios()["extra-sine"] == str(extra_system)
    scen = load_scenario("extra-sine")
    assert (scen.name, scen.system, scen.source) == ("extra-sine", NAME, str(extra_system))
    # a relative ECU file is taken from the scenario file's folder, as for any path
    assert scen.ecu.class_path == f"{extra_system.parent / 'ecus' / 'e.py'}:Ecu"


def test_the_error_lists_them_and_the_listing_shows_them(
    extra_system: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'; .*extra-sine"):
        load_scenario("nope")
    assert main(["scenarios"]) == 0
    assert "extra-sine" in capsys.readouterr().out


def test_without_the_system_the_name_is_unknown() -> None:
    assert "extra-sine" not in system_scenarios()
    with pytest.raises(ScenarioError, match="unknown scenario 'extra-sine'"):
        load_scenario("extra-sine")

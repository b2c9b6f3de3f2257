"""steer-sil: a software-in-the-loop ECU emulator for vehicle steering over CAN.

The one import package of the distribution ``steer-sil``. Its subpackages live in
the repository's top-level folders, linked into ``src/steer_sil/`` (the src layout):

``steer_sil.dbc``
    The CAN matrices (``*.dbc``) and their loader.
``steer_sil.plant``
    Physical models and the plant node.
``steer_sil.ecu``
    Control software and the ECU node.
``steer_sil.harness``
    Transports, clocks, launch, recording, analysis, scenarios, the CLI.

The Python API (:mod:`steer_sil.harness.api`): :func:`run` runs a scenario and
returns a :class:`RunResult`; :func:`scenario` builds a scenario in code.
"""

from __future__ import annotations

__all__ = ["RunResult", "__version__", "run", "scenario"]

__version__ = "0.2.0"

from steer_sil.harness.api import RunResult, run, scenario

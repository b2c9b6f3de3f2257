"""The public surface for code outside steer-sil: an own system, plant or ECU.

Out-of-tree code (a system package registered in the entry-point group
``steer_sil.systems``, a user ECU named by ``[ecu] class = "module:Class"``, a test
with the ``sil`` fixture) imports from here and from :mod:`steer_sil`, never from the
internal modules, which may move between releases. ``docs/adding-a-system.md`` and
``docs/user-ecu.md`` show them in use; ``examples/`` import only these.

Systems
    :class:`System` (the protocol a system implements), :class:`PlantAdapter`,
    :class:`EcuAdapter` and :class:`EcuBase` (a base for user ECUs),
    :class:`Section` (a scenario table a system adds), :class:`Criterion` and
    :class:`Evaluation` (pass criteria), :class:`Panel` (a report panel),
    :class:`RunContext` and :class:`RunData` (what evaluation and panels get),
    :func:`torque_tracking_error` and :func:`no_tracking` (the metrics of a
    torque-tracking criterion);
    :func:`get_system`, :func:`available_systems` and :func:`register_system`.
CAN
    :class:`Codec`, :class:`Decoded`, :class:`FrameSpec` and :func:`saturating` (a
    system's frames on its DBC); the EPS frames a user ECU of the bundled EPS
    system reads and sends (:class:`TasTorque`, :class:`InvRotor`,
    :class:`VgwVehicle`, :class:`InvStatus`, :class:`MotorCmd`, :class:`EcuStatus`,
    :class:`EcuDiag`).
Scenarios
    :class:`Scenario`, :class:`ScenarioError`, :func:`build_table` and :func:`check`
    (for a system's own tables), :class:`Mode`.
ECUs
    :func:`load_ecu_class` (a user ECU class from ``module:Class`` or a file),
    :class:`CalibrationError`.
"""

from __future__ import annotations

from steer_sil.ecu.calibration_file import CalibrationError
from steer_sil.harness.can.codec import Codec, Decoded
from steer_sil.harness.can.frames import FrameSpec, saturating
from steer_sil.harness.nodes.ecu import load_ecu_class
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.analysis import RunContext, RunData
from steer_sil.harness.scenario.model import Scenario, ScenarioError, build_table, check
from steer_sil.harness.systems import available as available_systems
from steer_sil.harness.systems import get as get_system
from steer_sil.harness.systems import register as register_system
from steer_sil.harness.systems.base import (
    Criterion,
    EcuAdapter,
    EcuBase,
    Evaluation,
    Panel,
    PlantAdapter,
    Section,
    System,
)
from steer_sil.harness.systems.eps.frames import (
    EcuDiag,
    EcuStatus,
    InvRotor,
    InvStatus,
    MotorCmd,
    TasTorque,
    VgwVehicle,
)
from steer_sil.harness.systems.tracking import no_tracking, torque_tracking_error

__all__ = [
    "CalibrationError",
    "Codec",
    "Criterion",
    "Decoded",
    "EcuAdapter",
    "EcuBase",
    "EcuDiag",
    "EcuStatus",
    "Evaluation",
    "FrameSpec",
    "InvRotor",
    "InvStatus",
    "Mode",
    "MotorCmd",
    "Panel",
    "PlantAdapter",
    "RunContext",
    "RunData",
    "Scenario",
    "ScenarioError",
    "Section",
    "System",
    "TasTorque",
    "VgwVehicle",
    "available_systems",
    "build_table",
    "check",
    "get_system",
    "load_ecu_class",
    "no_tracking",
    "register_system",
    "saturating",
    "torque_tracking_error",
]

"""The frames of ``dc_column.dbc`` as dataclasses, and their mapping onto the DBC.

The mapping table (:data:`FRAMES`) is the only place where DBC message and
signal names meet field names; steer-sil's codec compiles an encoder and a
decoder per row from the DBC (scales, offsets, ranges and E2E come from there).
The harness's ``SIL_*`` frames are added by steer-sil itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from steer_sil.extend import FrameSpec, saturating

__all__ = ["FRAMES", "CurrentCmd", "EcuStatus", "HandTorque", "MotorFeedback"]


@dataclass(frozen=True, slots=True)
class HandTorque:
    """``TSU_Torque``: hand torque on the torsion bar, N·m (-20..20); status 0 ok, 1 fault."""

    hand_torque_Nm: float
    status: int = 0


@dataclass(frozen=True, slots=True)
class MotorFeedback:
    """``MDU_Motor``: armature current, A; motor speed, rad/s; drive state and faults.

    ``drive_state``: 0 off, 1 running, 2 fault-off. ``fault_bits``: the plant's
    command receiver bits (steer-sil's ``RECEIVER_FAULT_*``).
    """

    current_A: float
    motor_speed_rad_s: float
    drive_state: int
    fault_bits: int


@dataclass(frozen=True, slots=True)
class CurrentCmd:
    """``ECU_CurrentCmd``: current reference i*, A (-80..80); bridge enable."""

    current_ref_A: float
    enable: bool


@dataclass(frozen=True, slots=True)
class EcuStatus:
    """``ECU_Status``: state (0 INIT, 1 ASSIST, 2 FAULT, 3 ASSIST_OFF), assist torque at
    the column, N·m, and the ECU's input E2E error count."""

    state: int
    assist_torque_ref_Nm: float
    input_errors: int


FRAMES: tuple[FrameSpec, ...] = saturating((
    FrameSpec("TSU_Torque", HandTorque, {"hand_torque_Nm": "HandTorque",
                                         "status": "TSU_Status"}),
    FrameSpec("MDU_Motor", MotorFeedback, {"current_A": "MotorCurrent",
                                           "motor_speed_rad_s": "MotorSpeed",
                                           "drive_state": "DriveState",
                                           "fault_bits": "DriveFault"}),
    FrameSpec("ECU_CurrentCmd", CurrentCmd, {"current_ref_A": "CurrentRef",
                                             "enable": "DriveEnable"}),
    FrameSpec("ECU_Status", EcuStatus, {"state": "EcuState",
                                        "assist_torque_ref_Nm": "AssistTorqueRef",
                                        "input_errors": "InputErrors"}),
), ("TSU_Torque", "MDU_Motor", "ECU_CurrentCmd", "ECU_Status"))
"""Field → signal per message; every sender clips at the DBC range."""

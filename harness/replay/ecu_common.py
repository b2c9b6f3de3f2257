"""What the ECU replays share: their constants, results and the ECU under replay."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from steer_sil.harness.nodes.ecu import EcuConfigError, EcuCore, make_ecu
from steer_sil.harness.replay.compare import (
    Comparison,
    Tolerances,
    pair_by_message,
)
from steer_sil.harness.replay.recording import (
    Recording,
)
from steer_sil.harness.replay.snapshot import snapshot
from steer_sil.harness.replay.verdict import (
    exit_status,
    summary_line,
    tolerances_dict,
    verdict_head,
)
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.xcp.ecu import XcpEcu, XcpUnavailableError, xcp_for_steps

__all__ = ["REASON_CYCLE", "REASON_STAMPS", "EcuReplayResult", "TimingReport"]


REASON_STAMPS = "arrival stamps"
REASON_CYCLE = "cycle vs input arrival"

_GROUP_GAP = 0.5  # frames of one cycle lie within this many periods (wall, pace included)
_DEADLINE_SLACK_S = 50e-6
"""Inputs logged up to this long (wall) before a cycle's estimated read time may have come
too late for it (the estimate includes the ECU's shortest wake-to-send lag)."""
_BACKTRACK_CYCLES = 40
"""How far back (in cycles) the resolution may revisit an ambiguous cycle."""
_BACKTRACK_BUDGET = 2000
"""Returns to an earlier cycle in one replay at most (the search then keeps what it has)."""
_BACKTRACK_PER_CYCLE = 32
"""Returns at most for one cycle that no cut reproduces."""
_CHECKPOINT_CYCLES = 50
"""The resolution keeps the ECU's state every this many cycles (to rebuild states)."""
_WIDE_WINDOW = 0.5
"""When no cut near the read time fits: cuts this many periods around it are tried."""
_READ_DELAY_S = 10e-6
"""The ECU reads its queue this soon after waking (inputs logged later go to the next cycle
unless the recorded frames say otherwise)."""


@dataclass
class TimingReport:
    """What a realtime replay found out about wall timing (lockstep: nothing depends on it).

    Attributes
    ----------
    dependent : dict
        Signal (``MESSAGE.SIGNAL``) → reasons it depends on wall timing.
    cycles : int
        ECU cycles replayed.
    ambiguous_cycles : int
        Cycles with inputs logged near their read time (or between it and their frames).
    resolved_cycles : int
        Of those, cycles whose recorded frames needed another cut than the likeliest.
    unresolved_cycles : int
        Ambiguous cycles whose recorded frames no cut reproduced.
    first_unresolved : int or None
        The ECU cycle index of the first of those.
    skipped_deadlines : int
        Deadlines the ECU's scheduler skipped after overruns (from the frames' times).
    clock_origin_lag_s : float or None
        First cycle's frames after the estimated clock origin, s (wall).
    note : str
    """

    dependent: dict[str, list[str]] = field(default_factory=dict)
    cycles: int = 0
    ambiguous_cycles: int = 0
    resolved_cycles: int = 0
    unresolved_cycles: int = 0
    skipped_deadlines: int = 0
    first_unresolved: int | None = None
    clock_origin_lag_s: float | None = None
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"dependent_signals": {k: v for k, v in sorted(self.dependent.items())},
                "cycles": self.cycles, "ambiguous_cycles": self.ambiguous_cycles,
                "resolved_cycles": self.resolved_cycles,
                "unresolved_cycles": self.unresolved_cycles,
                "skipped_deadlines": self.skipped_deadlines,
                "first_unresolved_cycle": self.first_unresolved,
                "clock_origin_lag_s": self.clock_origin_lag_s, "note": self.note}


@dataclass
class EcuReplayResult:
    """The outcome of :func:`replay_ecu`.

    Attributes
    ----------
    comparison : Comparison
    recording : Recording
    ecu : dict
        The replayed ECU: class, calibration, and whether it is a what-if.
    timing : TimingReport
    cycles : int
    frames_fed : int
    wall_time_s : float
    """

    comparison: Comparison
    recording: Recording
    ecu: dict[str, Any]
    timing: TimingReport
    cycles: int
    frames_fed: int
    wall_time_s: float
    tolerances: Tolerances

    @property
    def status(self) -> int:
        """Exit status: 0 same within tolerance, 1 different."""
        return exit_status(self.comparison)

    def verdict(self, plot: str | None = None) -> dict[str, Any]:
        """The strict-JSON verdict."""
        return {
            **verdict_head("replay-ecu", self.comparison, self.recording),
            "ecu": self.ecu,
            "replay": {"cycles": self.cycles, "frames_fed": self.frames_fed,
                       "wall_time_s": self.wall_time_s,
                       "tolerances": tolerances_dict(self.tolerances)},
            "timing": self.timing.to_dict(),
            "plot": plot,
        }

    def summary_line(self) -> str:
        """One line for the terminal."""
        c = self.comparison
        line = summary_line(c, f"{c.frames.paired} frame pairs over {self.cycles} cycles "
                            f"({self.recording.mode.value})", "signal(s)")
        u = self.timing.unresolved_cycles
        if u and not c.same:
            line += (f" — {u} cycle(s) whose inputs no assignment the log allows reproduced "
                     f"(first at cycle {self.timing.first_unresolved}): wall timing the log "
                     "cannot settle, or a changed ECU")
        return line


# --------------------------------------------------------------------------- the ECU


def _ecu_for(
    rec: Recording, scen: Scenario, ecu_class: type | None, dt_s: float,
) -> EcuCore:
    adapter = make_ecu(rec.system, scen, rec.codec, ecu_class)
    settings = xcp_for_steps(scen, rec.codec) if ecu_class is None else None
    if settings is not None:  # the run's XCP steps: the recorded commands are replayed
        try:
            adapter = XcpEcu(adapter, settings)
        except XcpUnavailableError as e:
            raise EcuConfigError(str(e)) from None
    return EcuCore(adapter, rec.codec, dt_s)


def _describe_ecu(core: EcuCore, scen: Scenario, rec: Recording, tag: str | None
                  ) -> dict[str, Any]:
    a = type(core.adapter)
    cal = scen.ecu.calibration or rec.system.default_calibration
    return {"class": f"{a.__module__}:{a.__qualname__}", "calibration": cal,
            "what_if": tag is not None, "what_if_tag": tag,
            "recorded_calibration": rec.scenario.ecu.calibration
            or rec.system.default_calibration,
            "recorded_class": rec.scenario.ecu.class_path or "system"}


def _snapshot(core: EcuCore) -> EcuCore:
    """A deep copy of the ECU's state (the codec is shared, not copied)."""
    return snapshot(core, core.codec)


def _same_bytes(recorded: Sequence[can.Message], replayed: Sequence[can.Message],
                name_of: Callable[[can.Message], str]) -> bool:
    for _, r, p in pair_by_message(recorded, replayed, name_of):
        if r is None or p is None or bytes(r.data) != bytes(p.data):
            return False
    return True


def _log_time(rec: Recording, i: int, t0: float) -> float | None:
    if 0 <= i < len(rec.frames):
        return float(rec.frames[i].timestamp) - t0
    return None



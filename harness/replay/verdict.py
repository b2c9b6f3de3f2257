"""The verdict of a replay (``replay-ecu``, ``replay-plant``): ``verdict.json`` and its plot.

Both replays end the same way: the comparison's verdict head (tool, same or
different, exit status, the comparison, the recording), the replay's own figures,
and ``divergence.png`` when something diverges (an old one is removed otherwise).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from steer_sil.harness.logs.strict_json import write_strict_json
from steer_sil.harness.replay.compare import Comparison, Tolerances, plot_divergence
from steer_sil.harness.replay.recording import Recording

__all__ = [
    "exactness",
    "exit_status",
    "summary_line",
    "tolerances_dict",
    "verdict_head",
    "write_replay_verdict",
]


def exit_status(comparison: Comparison) -> int:
    """0 same within tolerance, 1 different."""
    return 0 if comparison.same else 1


def exactness(comparison: Comparison) -> str:
    """How a same replay matched: ``bit-exact`` or the differences within tolerance."""
    if comparison.bit_exact:
        return "bit-exact"
    return f"{comparison.differences} difference(s) within tolerance"


def summary_line(comparison: Comparison, matched: str, what: str) -> str:
    """A replay's terminal line: ``same: <matched>, bit-exact`` (or the differences within
    tolerance), or ``different: N <what> out of tolerance; first divergence …``."""
    if comparison.same:
        return f"same: {matched}, {exactness(comparison)}"
    assert comparison.first is not None
    return (f"different: {len(comparison.diverging())} {what} out of tolerance; first "
            f"divergence {comparison.first.describe()}")


def verdict_head(tool: str, comparison: Comparison, recording: Recording) -> dict[str, Any]:
    """The first keys of a replay's ``verdict.json``."""
    return {
        "tool": tool,
        "verdict": "same" if comparison.same else "different",
        "exit_status": exit_status(comparison),
        **comparison.to_dict(),
        "recording": recording.describe(),
    }


def tolerances_dict(tolerances: Tolerances) -> dict[str, Any]:
    """The tolerances as the verdict states them."""
    return {"source": tolerances.source, "lsb": tolerances.lsb}


def write_replay_verdict(out_dir: Path, comparison: Comparison, title: str,
                         verdict: Callable[[str | None], dict[str, Any]]) -> dict[str, Path]:
    """Write ``verdict.json`` and, when something diverges, ``divergence.png``; their paths.

    ``verdict(plot)`` gives the verdict naming the plot file (None: no plot).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    png = out_dir / "divergence.png"
    drawn = plot_divergence(png, comparison, title)
    if drawn:
        paths["plot"] = png
    elif png.exists():
        png.unlink()
    write_strict_json(out_dir / "verdict.json", verdict(png.name if drawn else None))
    paths["verdict"] = out_dir / "verdict.json"
    return paths

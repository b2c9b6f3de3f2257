"""``report.png`` of a run: the system's panels, stacked (matplotlib, Agg backend).

The figure is built from :meth:`System.panels`: one row per panel (its height
relative to the others), a title line with the scenario, mode, bus and the
verdict, and the failed criteria named under it. Panels marked ``time_axis``
share the time axis.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from steer_sil.harness.logs.strict_json import atomic_output

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.harness.run.analysis import RunData
    from steer_sil.harness.systems.base import Panel

__all__ = ["FnPanel", "write_report"]


@dataclass(frozen=True)
class FnPanel:
    """A :class:`~steer_sil.harness.systems.base.Panel` made of a drawing function.

    Attributes
    ----------
    title : str
        Shown above the panel.
    draw_fn : callable
        ``draw_fn(ax, data, summary)``.
    height : float
        Relative height.
    time_axis : bool
        Shares the time axis with the other time panels.
    """

    title: str
    draw_fn: Callable[[Axes, RunData, Mapping[str, Any]], None]
    height: float = 1.0
    time_axis: bool = True

    def draw(self, ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
        """Draw onto ``ax``."""
        self.draw_fn(ax, data, summary)


def write_report(
    path: Path, data: RunData, summary: Mapping[str, Any], panels: Sequence[Panel]
) -> None:
    """Write the report figure to ``path`` (nothing when the run has no plant truth)."""
    # heavy (≈ 0.5 s): matplotlib is loaded only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, see above

    if not data.truth or data.truth.get("t_s") is None or data.truth["t_s"].size == 0:
        return
    if not panels:
        return
    heights = [float(p.height) for p in panels]
    fig = plt.figure(figsize=(11, 2.4 * sum(heights) + 1.2), constrained_layout=True)
    gs = fig.add_gridspec(len(panels), 1, height_ratios=heights)
    ok = bool(summary.get("passed"))
    failed = [c["name"] for c in summary.get("criteria", []) if not c.get("passed")]
    scen = summary.get("scenario", {})
    title = (f"{scen.get('name', '')} — {summary.get('mode', '')} on {summary.get('bus', '')}"
             f" — {'PASS' if ok else 'FAIL'}")
    if failed:
        title += "\nfailed: " + ", ".join(failed)
    fig.suptitle(title, fontsize=11)
    first_time: Axes | None = None
    last_time: Axes | None = None
    for i, panel in enumerate(panels):
        time_axis = getattr(panel, "time_axis", True)
        ax = fig.add_subplot(gs[i], sharex=first_time if time_axis else None)
        if time_axis and first_time is None:
            first_time = ax
        if time_axis:
            last_time = ax
        panel.draw(ax, data, summary)
        if panel.title and not ax.get_title():
            ax.set_title(panel.title, fontsize=9)
        ax.grid(True, lw=0.3)
    if last_time is not None:
        last_time.set_xlabel("time (s)")
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=80, format="png")
    finally:
        plt.close(fig)

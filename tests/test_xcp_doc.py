"""docs/xcp.md: its memory-map tables are the code's, its pyxcp example runs against an ECU node.

The example runs against ``steer-sil ecu --xcp`` in realtime on a host-local
udp_multicast bus (a port of its own), started as a process like a user would.
"""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import free_udp_port, strict_json

from steer_sil.ecu.autosteer import AutosteerController
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EpsController
from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import ControllerImage
from steer_sil.ecu.xcp_tractor import TractorXcpImage

DOC = Path(__file__).resolve().parents[1] / "docs" / "xcp.md"


def _table(text: str, heading: str) -> list[list[str]]:
    """The rows of the first table after the line starting with ``heading``."""
    lines = text[text.index("\n" + heading):].splitlines()[1:]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| name"))
    rows = []
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip("|").split("|")])
    return rows


def _check(rows: list[list[str]], img: ControllerImage, shape_column: bool) -> None:
    assert [r[0].strip("`") for r in rows] == [v.name for v in img.memory.variables]
    for r, v in zip(rows, img.memory.variables):
        cells = r[:4] + r[5:7] if shape_column else r[:6]
        name, kind, address, dtype, unit, limits = cells
        assert (kind, int(address, 16), dtype) == (v.kind, v.address, v.datatype), name
        assert unit == (v.unit or "–"), name
        lo, hi = (float(x) for x in limits.split(" … "))
        assert (lo, hi) == (v.lower, v.upper), name
        if shape_column:
            assert r[4] == ("×".join(map(str, v.shape)) or "1"), name
        assert r[-1].startswith(v.description), name


def test_the_memory_map_tables_are_the_code() -> None:
    text = DOC.read_text(encoding="utf-8")
    _check(_table(text, "`eps` (calibration `eps`"),
           EpsXcpImage(EpsController(load_calibration("eps"))), shape_column=True)
    _check(_table(text, "`tractor` (every calibration)"),
           TractorXcpImage(AutosteerController(load_tractor_calibration("tractor"))),
           shape_column=False)


def _example() -> str:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(r"```python\n(# example: pyxcp\n.*?)```", text, re.S)
    assert m is not None
    return m.group(1)


def test_the_pyxcp_example_runs_against_an_ecu_node(tmp_path: Path) -> None:
    pytest.importorskip("pyxcp")
    port = free_udp_port()
    code = _example().replace('GROUP, PORT = "239.74.163.2", 50123',
                              f'GROUP, PORT = "239.74.163.2", {port}')
    assert f", {port}" in code
    cmd = [sys.executable, "-m", "steer_sil.harness.cli", "ecu", "--scenario",
           "eps-standstill-sine", "--bus", f"udp_multicast:239.74.163.2:{port}", "--mode",
           "realtime", "--xcp", "--out", str(tmp_path), "--ready", "--lifeline"]
    with subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as node:
        try:
            assert node.stdout is not None and node.stdin is not None
            line = node.stdout.readline()
            assert line.startswith("READY"), line
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                exec(compile(code, str(DOC), "exec"), {"__name__": "xcp_example"})
        finally:
            assert node.stdin is not None
            node.stdin.close()  # the lifeline ends: the node stops
            node.wait(timeout=60)
    printed = out.getvalue()
    assert "ECU: steer_sil_eps" in printed
    assert "torque limit: 4.2" in printed and "reference: 4.2" in printed
    samples = re.search(r"samples: (.*)", printed)
    assert samples is not None and samples.group(1).startswith("[(")
    report = strict_json(tmp_path / "ecu.json")
    xcp = report["controller"]["xcp"]
    # 1, or 2 when a cycle fell between the two DOWNLOADs of the value (realtime)
    assert xcp["applied"] >= 1 and xcp["errors"] == 0 and xcp["dtos"] >= 20

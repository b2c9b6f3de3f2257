"""SocketCAN on a real vcan interface, inside a small VM (the host kernel has no CAN).

Boots Debian's kernel with virtme-ng under QEMU (TCG, no KVM: about 20 s on two
cores), loads ``vcan``, brings up ``vcan0`` and runs a 1000-frame SocketCAN round
trip through :func:`harness.transport.open_bus`. The VM sees the host's file system
(9p), so it runs this interpreter with the installed package.

Needs: ``qemu-system-x86`` and ``linux-image-amd64`` and ``busybox-static`` (Debian),
``virtme-ng`` (PyPI). Selected explicitly with ``-m vcan`` (.ci/run installs these).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.vcan

N_FRAMES = 1000
VM_TIMEOUT_S = 300.0

GUEST_SCRIPT = f"""\
import can
from steer_sil.harness.transport import open_bus, parse_bus_spec

print("AUTO", parse_bus_spec("auto"))
with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx:
    for i in range({N_FRAMES}):
        tx.send(can.Message(arbitration_id=0x123, data=i.to_bytes(4, "little"),
                            is_extended_id=False))
    got = []
    while len(got) < {N_FRAMES}:
        msg = rx.recv(timeout=5.0)
        if msg is None:
            break
        got.append(int.from_bytes(msg.data, "little"))
print("RESULT", "ok" if got == list(range({N_FRAMES})) else "bad", len(got))
"""


def _newest_kernel() -> Path | None:
    kernels = sorted(Path("/boot").glob("vmlinuz-*"))
    return kernels[-1] if kernels else None


def _vm_env(vng: str) -> dict[str, str]:
    """vng starts ``virtme-run`` from PATH: put vng's own folder first."""
    return {**os.environ, "PATH": f"{Path(vng).parent}{os.pathsep}{os.environ.get('PATH', '')}"}


def _vng() -> str | None:
    beside = Path(sys.executable).parent / "vng"
    return str(beside) if beside.exists() else shutil.which("vng")


def test_socketcan_round_trip_on_vcan_in_vm(tmp_path: Path) -> None:
    vng, kernel = _vng(), _newest_kernel()
    missing = [
        what
        for what, found in (
            ("vng (pip install virtme-ng)", vng),
            (
                "qemu-system-x86_64 (apt-get install qemu-system-x86)",
                shutil.which("qemu-system-x86_64"),
            ),
            ("/boot/vmlinuz-* (apt-get install linux-image-amd64)", kernel),
            ("busybox (apt-get install busybox-static)", shutil.which("busybox")),
        )
        if not found
    ]
    if missing:
        pytest.fail(f"the vcan VM test needs: {', '.join(missing)}", pytrace=False)
    assert vng is not None and kernel is not None

    script = tmp_path / "guest_round_trip.py"
    script.write_text(GUEST_SCRIPT)
    guest = (
        "modprobe vcan && ip link add vcan0 type vcan && ip link set up vcan0 && "
        f"cd / && {sys.executable} {script}"
    )
    proc = subprocess.run(
        [vng, "--run", str(kernel), "--disable-kvm", "--force-9p", "--exec", guest],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=VM_TIMEOUT_S,
        cwd=tmp_path,
        check=False,
        env=_vm_env(vng),
    )
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"vng exited with {proc.returncode}:\n{output[-4000:]}"
    assert "AUTO socketcan:vcan0" in output, output[-4000:]
    assert f"RESULT ok {N_FRAMES}" in output, output[-4000:]


SHORT_SCENARIO = """\
[scenario]
name = "vm-short"
system = "eps"
description = "short lockstep run for the vcan VM"
duration_s = 0.4

[driver]
kind = "sine"
amplitude_deg = 180.0
frequency_hz = 0.5
start_s = 0.25
fade_in_s = 0.1

[criteria]
torque_tracking_rms_max = 1.0
hand_torque_in_calibration_range = false
"""


def test_lockstep_run_on_vcan_matches_udp_multicast(tmp_path: Path) -> None:
    """The product on real SocketCAN: ``steer-sil run`` with the default bus inside the VM.

    With vcan0 up, ``auto`` resolves to ``socketcan:vcan0``: the plant, the ECU and
    the recorder run as three processes on SocketCAN. The lockstep result must be
    identical, byte for byte, to the same scenario run on the host over
    udp_multicast: the transport does not change the simulation.
    """
    from steer_sil.harness.run import run_scenario

    vng, kernel = _vng(), _newest_kernel()
    if vng is None or kernel is None or shutil.which("qemu-system-x86_64") is None:
        pytest.fail("the vcan VM test needs vng, qemu-system-x86_64 and /boot/vmlinuz-*",
                    pytrace=False)
    scen = tmp_path / "vm-short.toml"
    scen.write_text(SHORT_SCENARIO)
    host = run_scenario(scen, bus="udp_multicast", out_dir=tmp_path / "host", report=False)
    assert host.status == 0, host.summary["reason"]

    vm_out = tmp_path / "vm"
    guest = (
        "modprobe vcan && ip link add vcan0 type vcan && ip link set up vcan0 && "
        f"cd {tmp_path} && {sys.executable} -m harness.cli run {scen} --out {vm_out} "
        "--no-report; echo RUN-EXIT $?"
    )
    proc = subprocess.run(
        [vng, "--run", str(kernel), "--disable-kvm", "--force-9p", "--memory", "2G",
         "--rwdir", str(tmp_path), "--exec", guest],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=VM_TIMEOUT_S * 2,
        cwd=tmp_path, check=False, env=_vm_env(vng),
    )
    output = proc.stdout + proc.stderr
    assert "RUN-EXIT 0" in output, output[-4000:]
    import json

    summary = json.loads((vm_out / "summary.json").read_text())
    assert summary["bus"] == "socketcan:vcan0"
    assert summary["processes"]["kind"] == "processes"
    assert summary["e2e_errors"]["total"] == 0
    for name in ("decoded_signals.csv", "plant_truth.csv"):
        assert (vm_out / name).read_bytes() == (host.run_dir / name).read_bytes(), name

"""Bus specs, host-local udp_multicast (TTL 0), round trips, --bus option."""

from __future__ import annotations

import argparse
import socket
from pathlib import Path

import can
import pytest

from steer_sil.harness import transport
from steer_sil.harness.transport import (
    BusSpec,
    BusSpecError,
    add_bus_argument,
    open_bus,
    parse_bus_spec,
    socketcan,
)
from steer_sil.harness.transport.udp_multicast import multicast_hop_limit, receive_buffer_bytes

FORMS = (
    "accepted forms: socketcan:<interface>, udp_multicast[:<group>[:<port>]], "
    "virtual[:<channel>], auto"
)
UDP_DEFAULT = BusSpec("udp_multicast", "239.74.163.2", 43113, 0)


def _frame(i: int) -> can.Message:
    return can.Message(
        arbitration_id=0x100 + i % 0x100, data=i.to_bytes(4, "little"), is_extended_id=False
    )


# --------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("socketcan:vcan0", BusSpec("socketcan", "vcan0")),
        ("udp_multicast", UDP_DEFAULT),
        ("udp_multicast:239.1.2.3", BusSpec("udp_multicast", "239.1.2.3", 43113)),
        ("udp_multicast:239.1.2.3:5000", BusSpec("udp_multicast", "239.1.2.3", 5000)),
        ("udp_multicast:[ff15::1]", BusSpec("udp_multicast", "ff15::1", 43113)),
        ("udp_multicast:[FF15::1]:6000", BusSpec("udp_multicast", "ff15::1", 6000)),
        ("virtual", BusSpec("virtual", "steer-sil")),
        ("virtual:bench", BusSpec("virtual", "bench")),
        (" virtual:bench ", BusSpec("virtual", "bench")),
    ],
)
def test_parse_bus_spec(spec: str, expected: BusSpec) -> None:
    assert parse_bus_spec(spec) == expected


@pytest.mark.parametrize(
    "spec",
    [
        "socketcan:vcan0",
        "udp_multicast:239.1.2.3:5000",
        "udp_multicast:[ff15::1]:6000",
        "virtual:bench",
    ],
)
def test_str_round_trips(spec: str) -> None:
    parsed = parse_bus_spec(spec)
    assert str(parsed) == spec
    assert parse_bus_spec(str(parsed)) == parsed


@pytest.mark.parametrize(
    ("spec", "reason"),
    [
        ("can0", "unknown interface 'can0'"),
        ("pcan:PCAN_USBBUS1", "unknown interface 'pcan'"),
        ("socketcan", "socketcan needs an interface name"),
        ("socketcan:", "socketcan needs an interface name"),
        ("socketcan:a/b", "'a/b' is not a network interface name"),
        ("socketcan:vcan0123456789abc", "'vcan0123456789abc' is not a network interface name"),
        (
            "udp_multicast:10.0.0.1",
            "group 10.0.0.1 is not a multicast address "
            "(expected IPv4 in 224.0.0.0/4 or IPv6 in ff00::/8)",
        ),
        (
            "udp_multicast:localhost",
            "group 'localhost' is not an IP address (IPv6 must be in brackets)",
        ),
        ("udp_multicast:239.1.2.3:0", "port '0' is not an integer in 1..65535"),
        ("udp_multicast:239.1.2.3:70000", "port '70000' is not an integer in 1..65535"),
        ("udp_multicast:239.1.2.3:x", "port 'x' is not an integer in 1..65535"),
        ("udp_multicast:[ff15::1", "IPv6 group has no closing ']'"),
        ("udp_multicast:[ff15::1]5", "expected ':<port>' after the IPv6 group, got '5'"),
        ("udp_multicast:[239.1.2.3]", "IPv6 group '239.1.2.3' must be written in brackets"),
        ("virtual:", "empty virtual channel name"),
    ],
)
def test_parse_bus_spec_errors_exact_text(spec: str, reason: str) -> None:
    with pytest.raises(BusSpecError) as excinfo:
        parse_bus_spec(spec)
    assert str(excinfo.value) == f"invalid bus spec {spec!r}: {reason}; {FORMS}"
    assert isinstance(excinfo.value, ValueError)


def test_ipv4_hop_limit_message_is_one_line() -> None:
    with pytest.raises(BusSpecError) as excinfo:
        parse_bus_spec("udp_multicast:10.0.0.1")
    assert "\n" not in str(excinfo.value)


@pytest.mark.parametrize("spec", [None, "", "auto"], ids=["none", "empty", "auto"])
def test_default_without_vcan_is_udp_multicast(
    spec: str | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(socketcan, "detect_vcan", lambda: None)
    assert parse_bus_spec(spec) == UDP_DEFAULT


def test_default_with_vcan_is_socketcan(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(socketcan, "detect_vcan", lambda: "vcan0")
    assert parse_bus_spec("auto") == BusSpec("socketcan", "vcan0")


def _fake_netdev(root: Path, name: str, if_type: int, flags: int, virtual: bool) -> None:
    parent = root / "devices" / ("virtual" if virtual else "pci0000:00/0000:00:1f.0") / "net"
    node = parent / name
    node.mkdir(parents=True)
    (node / "type").write_text(f"{if_type}\n")
    (node / "flags").write_text(f"{flags:#x}\n")
    (root / "class" / "net").mkdir(parents=True, exist_ok=True)
    (root / "class" / "net" / name).symlink_to(node)


def test_detect_vcan_picks_up_virtual_can_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(socketcan, "_socketcan_usable", lambda: True)
    _fake_netdev(tmp_path, "lo", 772, 0x9, virtual=True)
    _fake_netdev(tmp_path, "can0", 280, 0x41, virtual=False)  # real controller: never
    _fake_netdev(tmp_path, "vcan0", 280, 0x0, virtual=True)  # down
    net = tmp_path / "class" / "net"
    assert socketcan.detect_vcan(net) is None
    _fake_netdev(tmp_path, "vcan1", 280, 0xC1, virtual=True)  # up
    assert socketcan.detect_vcan(net) == "vcan1"
    monkeypatch.setattr(socketcan, "_socketcan_usable", lambda: False)
    assert socketcan.detect_vcan(net) is None


def test_detect_vcan_on_missing_sysfs(tmp_path: Path) -> None:
    assert socketcan.detect_vcan(tmp_path / "nope") is None


# --------------------------------------------------------------------------- --bus


def test_add_bus_argument_parses_to_bus_spec(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(socketcan, "detect_vcan", lambda: None)
    parser = argparse.ArgumentParser()
    add_bus_argument(parser)
    assert parser.parse_args(["--bus", "virtual:x"]).bus == BusSpec("virtual", "x")
    assert parser.parse_args([]).bus == UDP_DEFAULT
    help_text = parser.format_help()
    assert "--bus SPEC" in help_text and "socketcan:vcan0" in help_text


def test_add_bus_argument_rejects_bad_spec(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="steer-sil")
    add_bus_argument(parser)
    with pytest.raises(SystemExit) as excinfo:
        parser.parse_args(["--bus", "can0"])
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --bus: invalid bus spec 'can0': unknown interface 'can0'; {FORMS}" in err


# --------------------------------------------------------------------------- udp_multicast


def test_udp_multicast_hop_limit_reads_back_zero(udp_bus_spec: BusSpec) -> None:
    with open_bus(udp_bus_spec) as bus:
        assert multicast_hop_limit(bus) == 0
        for sock in bus.sockets:  # type: ignore[attr-defined]
            assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0


def test_open_bus_refuses_hop_limit_one(udp_bus_spec: BusSpec) -> None:
    spec = BusSpec("udp_multicast", udp_bus_spec.channel, udp_bus_spec.port, hop_limit=1)
    with pytest.raises(BusSpecError) as excinfo:
        open_bus(spec)
    assert str(excinfo.value) == (
        "refusing udp_multicast with hop_limit=1: expected 0 "
        "(host-local, nothing may leave this host)"
    )
    assert transport.open_buses() == []


def test_multicast_hop_limit_rejects_other_buses() -> None:
    with open_bus("virtual:hop"), pytest.raises(TypeError, match="got VirtualBus"):
        multicast_hop_limit(transport.open_buses()[0])


def test_udp_multicast_receive_buffer_enlarged(udp_bus_spec: BusSpec) -> None:
    with open_bus(udp_bus_spec, rcvbuf_bytes=4 << 20) as bus:
        # Linux doubles the value for bookkeeping; without root it is capped.
        assert receive_buffer_bytes(bus) >= min(4 << 20, _rmem_max())


def _rmem_max() -> int:
    try:
        return int(Path("/proc/sys/net/core/rmem_max").read_text())
    except OSError:
        return 0


def test_udp_multicast_round_trip_2000_frames_in_order(udp_bus_spec: BusSpec) -> None:
    n = 2000
    with open_bus(udp_bus_spec) as tx, open_bus(udp_bus_spec) as rx:
        for i in range(n):
            tx.send(_frame(i))
        got: list[int] = []
        while len(got) < n:
            msg = rx.recv(timeout=2.0)
            if msg is None:
                break
            assert msg.is_rx
            got.append(int.from_bytes(msg.data, "little"))
    assert got == list(range(n))


def test_udp_multicast_drops_own_frames_unless_asked(udp_bus_spec: BusSpec) -> None:
    with (
        open_bus(udp_bus_spec) as a,
        open_bus(udp_bus_spec, receive_own_messages=True) as b,
    ):
        a.send(_frame(1))  # a must not hear this ...
        b.send(_frame(2))  # ... but this, and b hears both
        msg_a = a.recv(timeout=2.0)
        assert msg_a is not None and (bytes(msg_a.data), msg_a.is_rx) == (b"\x02\0\0\0", True)
        msgs_b = [b.recv(timeout=2.0), b.recv(timeout=2.0)]
        assert [(m.data[0], m.is_rx) for m in msgs_b if m is not None] == [(1, True), (2, False)]


# --------------------------------------------------------------------------- virtual


def test_virtual_round_trip() -> None:
    n = 500
    with open_bus("virtual:rt") as tx, open_bus("virtual:rt") as rx:
        for i in range(n):
            tx.send(_frame(i))
        got = []
        for _ in range(n):
            msg = rx.recv(timeout=1.0)
            assert msg is not None
            got.append(int.from_bytes(msg.data, "little"))
        assert tx.recv(timeout=0.0) is None  # no own echo by default
    assert got == list(range(n))


def test_udp_multicast_non_blocking_drain_skips_own_frames(udp_bus_spec: BusSpec) -> None:
    with open_bus(udp_bus_spec) as a, open_bus(udp_bus_spec) as b, open_bus(udp_bus_spec) as c:
        a.send(_frame(1))  # queued at a first, then dropped as a's own frame
        b.send(_frame(2))
        seen = [c.recv(timeout=2.0), c.recv(timeout=2.0)]
        assert [m.data[0] for m in seen if m is not None] == [1, 2]  # both delivered
        msg = a.recv(timeout=0.0)
        assert msg is not None and msg.data[0] == 2
        assert a.recv(timeout=0.0) is None

"""steer_sil.harness.replay.snapshot: copies of a node core keep no link to the original through functions."""

from __future__ import annotations

import copy
import threading
from typing import Any

from steer_sil.harness.replay.snapshot import snapshot


class Target:
    def __init__(self) -> None:
        self.value = 0.0

    def __call__(self) -> float:
        return self.value


class Plant:
    """A closure, a function generated into its own namespace, and a bound default."""

    def __init__(self) -> None:
        self.target = Target()
        self.closure = lambda: self.target.value
        ns: dict[str, Any] = {"ref": self.target.__call__}
        exec("def by_global():\n    return ref()\n"
             "def by_default(ref=ref):\n    return ref()\n", ns)
        self.by_global = ns["by_global"]
        self.by_default = ns["by_default"]
        self.lock_in_namespace = threading.Lock()  # kept out of the object: not copyable
        ns["lock"] = self.lock_in_namespace
        del self.lock_in_namespace

    def reads(self) -> tuple[float, float, float]:
        return self.closure(), self.by_global(), self.by_default()


def test_a_copy_reads_its_own_state() -> None:
    a = Plant()
    a.target.value = 1.0
    b = snapshot(a)
    b.target.value = 2.0
    assert a.reads() == (1.0, 1.0, 1.0)
    assert b.reads() == (2.0, 2.0, 2.0)
    assert b.by_global.__globals__["lock"] is a.by_global.__globals__["lock"]  # shared


def test_plain_deepcopy_keeps_the_links_the_snapshot_cuts() -> None:
    a = Plant()
    b = copy.deepcopy(a)
    b.target.value = 2.0
    assert b.reads() == (0.0, 0.0, 0.0)  # what the replays must not do


def test_shared_objects_are_not_copied() -> None:
    a = Plant()
    b = snapshot(a, a.target)
    assert b.target is a.target
    assert b.by_default() == a.by_default()

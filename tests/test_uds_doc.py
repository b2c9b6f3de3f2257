"""docs/diagnostics.md's DTC and DID tables are the ones the servers serve."""

from __future__ import annotations

import difflib
import json
from pathlib import Path

import pytest

from steer_sil.ecu.dtc import EPS_DTCS, tractor_dtcs
from steer_sil.harness.diag.doc import BEGIN, END, description, reference_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "diagnostics.md"


def test_the_generated_reference_in_the_doc_is_up_to_date() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    have = text[text.index(BEGIN):]
    want = reference_markdown()
    if have != want:
        diff = "".join(list(difflib.unified_diff(
            have.splitlines(keepends=True), want.splitlines(keepends=True),
            "docs/diagnostics.md", "generated", n=1))[:40])
        pytest.fail("docs/diagnostics.md's reference differs from the tables; replace "
                    "everything from its BEGIN marker with "
                    f"steer_sil.harness.diag.doc.reference_markdown()\n{diff}", pytrace=False)


def test_every_dtc_is_in_the_doc_and_in_the_description() -> None:
    text = DOC.read_text(encoding="utf-8")
    desc = json.loads(json.dumps(description()))
    for system, table in (("eps", EPS_DTCS), ("tractor", tractor_dtcs())):
        assert [d["number"] for d in desc["ecus"][system]["dtcs"]] == [
            e.number for e in table.entries]
        for e in table.entries:
            assert f"| {e.code} | 0x{e.number:06X} | `{e.name}` |" in text
    assert desc["ecus"]["eps"]["can_ids"] == {"physical": 0x7A0, "functional": 0x7DF,
                                              "response": 0x7A8}

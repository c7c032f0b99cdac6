"""The census of the thesis's claims: complete, each claim judged by the page row it names (by the
pages' own rules), and the rest not attempted with a cost."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import pytest

from tapdem import cli
from tapdem.studies.census import NOT_A_RESULT, NOT_ATTEMPTED, direct_taps, judge, load_claims
from tapdem.errors import InputError
from tapdem.studies.reproduce import Row

ROOT = Path(__file__).resolve().parents[1]


def test_every_claim_of_chapters_3_to_6_is_there_once_with_what_it_needs():
    claims = load_claims()
    ids = [c["id"] for c in claims]
    assert len(ids) == len(set(ids)) == 170
    chapters = Counter(c["section"].lstrip("§")[0] for c in claims)
    assert chapters == {"3": 64, "4": 37, "5": 35, "6": 34}
    for c in claims:
        assert c["words"].strip() and c["section"].startswith("§") and c["role"] in (
            "result", "protocol", "method", "hypothesis", "expectation"), c["id"]
        n = c["needs"]
        assert n["taps"] >= 200 and n["realizations"] >= 5 and n["cases"] >= 1, c["id"]
        assert n.get("shared_taps", 0) in (0, 650), c["id"]  # only Chapter 3's Γ = 3 base is shared
    # the branches' direct test: the base once, then each branch (§3.1-3.2: 25 × (650 + 2 × 6000))
    k = next(c for c in claims if c["id"] == "3.2-k")
    assert direct_taps(k["needs"]) == 25 * (650 + 2 * 6000)
    # Fig. 3.1's peak after 650 taps is judged by the ensemble that reaches 650 (tapdem reproduce fig31),
    # not by the 60-tap sweep, which could only ever leave it unresolved
    from tapdem.studies.reproduce import FIG31_ROW

    assert [c["rows"] for c in claims if c["id"] in ("3.1-b", "3.1-f")] == [[["chapter3", FIG31_ROW]]] * 2
    # the 24 values of Tables 4.1 and 5.1 are all there and each is judged by its page row
    table = [c for c in claims if re.match(r"[45]\.2-T\d\d$", c["id"])]
    assert len(table) == 24 and all(len(c["rows"]) >= 1 for c in table)


def _row(q, verdict):
    return Row(q, "t", "v", "4", "60", (verdict, ""))


def test_a_claim_takes_the_verdict_of_the_rows_that_judge_it():
    claim = {"id": "x", "role": "result", "rows": [["chapter4", "A"], ["chapter4", "B"]]}
    agree, dis, nr = _row("A row", "agrees"), _row("B row", "disagrees"), _row("B row", "not resolved")
    assert judge(claim, {"chapter4": [agree, _row("B row", "agrees")]})[0] == "agrees"
    assert judge(claim, {"chapter4": [agree, dis]})[0] == "disagrees"
    assert judge(claim, {"chapter4": [agree, nr]})[0] == "not resolved"
    with pytest.raises(InputError, match="claim x: no row of chapter4 starts with 'B'"):
        judge(claim, {"chapter4": [agree]})  # a renamed row must be renamed in the claims
    assert judge({"id": "y", "role": "result", "rows": []}, {})[0] == NOT_ATTEMPTED
    assert judge({"id": "z", "role": "protocol", "rows": []}, {})[0] == NOT_A_RESULT


@pytest.mark.skipif(not (ROOT / "reproduce" / "chapter4" / "ensemble.json").exists(),
                    reason="no kept ensembles beside the tests (a source tree without reproduce/)")
def test_the_census_from_the_kept_ensembles_judges_every_mapped_claim(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert cli.main(["reproduce", "census", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "census.md").read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if re.match(r"\| [0-9]\.[0-9T-]", line)]
    claims = load_claims()
    assert [line.split(" | ")[0][2:] for line in lines] == [c["id"] for c in claims]
    total = [line for line in text.splitlines() if line.startswith("| **all** |")][0]
    counts = [int(x.strip("* ")) for x in total.split("|")[2:-1]]
    assert counts[0] == 170 and sum(counts[1:]) == 170
    for c, line in zip(claims, lines):
        verdict = line.rsplit(" | ", 1)[1]
        if c["rows"]:
            assert re.match(r"\*\*(agrees|disagrees|not resolved)\*\*", verdict), c["id"]
        elif c["role"] in ("protocol", "method"):
            assert verdict.startswith("**not a result**"), c["id"]
        else:
            assert verdict.startswith("**not attempted**") and "core-hours" in verdict, c["id"]

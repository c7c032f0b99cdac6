"""The census of the thesis's claims: every claim of Chapters 3-6 of Ching (2014), with tapdem's value
and verdict where a reproduction page judges it, or *not attempted* with what a direct test would cost.

The claims are data (``tapdem/studies/data/thesis_claims.json``): the thesis's words, section and figure, the
kind of claim, the taps and realizations it rests on, and the page rows that judge it (``rows``: the
page and the start of the row's quantity). Nothing of tapdem's is typed in: each value and verdict is
the row of the page as :func:`tapdem.studies.reproduce.page_rows` computes it from the ensembles, by the same
rules (docs/reproduce/README.md, "The one table"). ``tapdem reproduce census`` writes
docs/reproduce/census.md.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from importlib import resources

from ..errors import InputError

__all__ = ["load_claims", "judge", "direct_taps", "write_census", "ATTEMPTED", "NOT_ATTEMPTED", "NOT_A_RESULT"]

NOT_ATTEMPTED = "not attempted"
NOT_A_RESULT = "not a result"
ATTEMPTED = ("agrees", "disagrees", "not resolved")
CHAPTER_OF = {"3": "Chapter 3: relaxation case studies", "4": "Chapter 4: solid vs. periodic walls",
              "5": "Chapter 5: horizontal vs. vertical tapping", "6": "Chapter 6: conclusions and future work"}
#: roles of a statement that is not a result to reproduce: how the thesis ran, or what it measured with
PROTOCOL_ROLES = ("protocol", "method")


def load_claims() -> list[dict]:
    """The thesis's claims, in the thesis's order (``tapdem/studies/data/thesis_claims.json``)."""
    text = resources.files("tapdem.studies").joinpath("data", "thesis_claims.json").read_text(encoding="utf-8")
    return json.loads(text)["claims"]


def _chapter(claim: dict) -> str:
    s = claim["section"].lstrip("§")
    return s[0] if s[:1] in CHAPTER_OF else "6"


def judge(claim: dict, rows: dict[str, list]) -> tuple[str, list]:
    """(status, the page rows that judge it) of one claim. ``rows``: page key -> that page's rows
    (:func:`tapdem.studies.reproduce.page_rows`). The status of a claim judged by several rows: *disagrees*
    if one disagrees, *agrees* if all agree, else *not resolved*. A claim a page should judge whose
    row is missing is an error (a renamed row must be renamed in the claims too)."""
    found = []
    for page, prefix in claim["rows"]:
        if page not in rows:
            continue
        hit = [r for r in rows[page] if r.quantity.startswith(prefix)]
        if not hit:
            raise InputError(f"claim {claim['id']}: no row of {page} starts with {prefix!r}")
        found.append((page, hit[0]))
    if not found:
        return (NOT_A_RESULT if claim["role"] in PROTOCOL_ROLES else NOT_ATTEMPTED), []
    kinds = [r.verdict[0] for _, r in found]
    if "disagrees" in kinds:
        return "disagrees", found
    if all(k == "agrees" for k in kinds):
        return "agrees", found
    return "not resolved", found


def direct_taps(needs: dict) -> int:
    """The thesis taps a direct test takes: per realization, the taps of a base its cases share
    (``shared_taps``: Chapter 3's Γ = 3 base, run once before its branches) and each case's ``taps``."""
    return needs["realizations"] * (needs.get("shared_taps", 0) + needs["cases"] * needs["taps"])


def _cost(claim: dict, tap_seconds: float) -> str:
    n = claim["needs"]
    taps = direct_taps(n)
    hours = taps * tap_seconds / 3600
    how = (f"{n['realizations']} × ({n['shared_taps']:,} + {n['cases']} × {n['taps']:,})" if n.get("shared_taps")
           else f"{n['cases']} × {n['realizations']} × {n['taps']:,}")
    return f"{taps:,} thesis taps ({how}: {n['why']}): {hours:,.0f} core-hours at {tap_seconds:g} s per tap"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def write_census(rows: dict[str, list], out: str, *, tap_seconds: float, provenance: str = "") -> str:
    """Write ``out/census.md``: every claim with its status; returns the path."""
    claims = load_claims()
    judged = [(c, *judge(c, rows)) for c in claims]
    by_status = Counter(s for _, s, _ in judged)
    lines = ["# Every claim of the thesis: the census", ""]
    if provenance:
        lines += [provenance, ""]
    lines += [
        "Every claim of Chapters 3–6 of Ching (2014), one per line, compound sentences split: each "
        "statement of a measured result, trend, comparison, number or conclusion, and each statement of "
        "how the thesis ran (*protocol*, *method*: not a result to reproduce, stated so that none is left "
        "out). A claim a reproduction page judges has that page's value and verdict, by the page's rules "
        "(docs/reproduce/README.md, \"The one table\"); the others are *not attempted*, with the thesis "
        "taps a direct test would take (at the thesis's scale: its cases × realizations × taps, with the "
        "taps of a base that the cases share, Chapter 3's Γ = 3 base of its branches, counted once) and "
        "their cost at today's measured speed. The thesis's in-text figure numbers are section numbers "
        "(every figure cited in §3.2 is called \"Figure 3.2\"); *where* gives the real figure, by the "
        "order and content of the captions.", ""]
    lines += ["| | claims | agrees | disagrees | not resolved | not attempted | not a result |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for ch, title in CHAPTER_OF.items():
        cnt = Counter(s for c, s, _ in judged if _chapter(c) == ch)
        lines.append(f"| {title} | {sum(cnt.values())} | " + " | ".join(
            str(cnt[k]) for k in (*ATTEMPTED, NOT_ATTEMPTED, NOT_A_RESULT)) + " |")
    lines.append(f"| **all** | **{len(claims)}** | " + " | ".join(
        f"**{by_status[k]}**" for k in (*ATTEMPTED, NOT_ATTEMPTED, NOT_A_RESULT)) + " |")
    lines.append("")
    for ch, title in CHAPTER_OF.items():
        lines += [f"## {title}", "", "| claim | where | the thesis's words | kind | tapdem | verdict |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for c, status, found in judged:
            if _chapter(c) != ch:
                continue
            where = f"{c['section']}, {c['where']}"
            kind = c["type"] + ("" if c["role"] == "result" else f" ({c['role']})")
            if found:
                value = "; ".join(f"{r.value} ([{page}]({page}.md): {r.quantity})" for page, r in found)
                verdict = f"**{status}**" + "".join(
                    f" — {r.verdict[0]}" + (f" ({r.verdict[1]})" if r.verdict[1] else "") for _, r in found
                    if len(found) > 1 or r.verdict[1])
            elif status == NOT_A_RESULT:
                value, verdict = "—", f"**{NOT_A_RESULT}** (how the thesis ran: the pages' scale tables say what tapdem ran)"
            else:
                value, verdict = "—", f"**{NOT_ATTEMPTED}**: {_cost(c, tap_seconds)}"
            lines.append(f"| {c['id']} | {_cell(where)} | {_cell(c['words'])} | {kind} | {_cell(value)} | "
                         f"{_cell(verdict)} |")
        lines.append("")
    path = os.path.join(out, "census.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")
    return path

"""`tapdem bench --write docs/performance.md` appends its record to the page's "Records" section,
its last section (docs/performance.md); the benchmark itself is never run by the tests."""

from __future__ import annotations

import shutil

from tapdem.bench import RECORDS_HEADING, write_record

from conftest import REPO

PAGE = REPO / "docs" / "performance.md"

RESULT = {
    "machine": {"cpu": "test CPU", "cores": 2, "platform": "Linux", "python": "3.11", "tapdem": "0.1.0",
                "commit": "abc1234", "date": "2026-12-17 10:00 UTC", "build": "gcc 12.2.0, -march=x86-64"},
    "particles": 3456, "dt": 6.6969e-6, "repeats": 3,
    "rest_particle_steps_per_s": 8.0e6, "rest_runs": [7.9e6, 8.0e6, 8.1e6],
    "tap_particle_steps_per_s": 1.8e7, "tap_runs": [1.7e7, 1.8e7, 1.9e7],
}


def _sections(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.startswith("## ")]


def test_the_records_are_the_last_section_of_the_page():
    assert _sections(PAGE.read_text(encoding="utf-8"))[-1] == RECORDS_HEADING


def test_a_record_lands_in_the_records_section(tmp_path):
    page = tmp_path / "performance.md"
    shutil.copy(PAGE, page)
    before = page.read_text(encoding="utf-8")
    write_record(RESULT, page, "tapdem bench --repeats 3")
    after = page.read_text(encoding="utf-8")
    assert after.startswith(before)
    added = after[len(before):]
    assert "### 2026-12-17 10:00 UTC" in added and "- build: gcc 12.2.0, -march=x86-64" in added
    assert "| particle-steps/s at rest | 8.000e+06 |" in added
    assert _sections(after) == _sections(before)          # no new section: the record is under Records


def test_a_page_without_records_gets_the_section(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Performance\n\n## Build choices\n\ntext\n", encoding="utf-8")
    write_record(RESULT, page, "tapdem bench")
    text = page.read_text(encoding="utf-8")
    assert _sections(text) == ["## Build choices", RECORDS_HEADING]
    assert text.index(RECORDS_HEADING) < text.index("### 2026-12-17 10:00 UTC")
    write_record(RESULT, tmp_path / "new.md", "tapdem bench")
    assert _sections((tmp_path / "new.md").read_text(encoding="utf-8")) == [RECORDS_HEADING]

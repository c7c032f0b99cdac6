"""Layers of the Python package (docs/architecture.md, Python): tapdem.analysis computes on arrays;
it never imports the figures, the run files, the loader between them, the simulation or the
Fortran core, so figures -> analysis and rundata -> analysis are one-way (no import circle).

The imports are read from the installed sources with ``ast``, function-level (lazy) imports
included: importing a module of the package would run ``tapdem/__init__.py``, which loads the core
anyway.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

import tapdem.analysis

#: what an analysis module may import from tapdem: its own package and the exceptions
ALLOWED = ("tapdem.analysis", "tapdem.errors")

ANALYSIS_FILES = sorted(pathlib.Path(tapdem.analysis.__file__).parent.glob("*.py"))


def _imported_modules(path: pathlib.Path, package: str) -> set[str]:
    """Every module named by an import statement anywhere in ``path`` (relative imports resolved
    against ``package``; ``from X import name`` counted as ``X.name``, a name may be a module)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


def test_analysis_is_found():
    assert {p.name for p in ANALYSIS_FILES} >= {"fits.py", "order.py", "plateaus.py", "data.py", "packing.py"}


@pytest.mark.parametrize("path", ANALYSIS_FILES, ids=lambda p: p.name)
def test_analysis_imports_only_analysis_and_errors_from_tapdem(path):
    inside = {m for m in _imported_modules(path, "tapdem.analysis") if m == "tapdem" or m.startswith("tapdem.")}
    outside = sorted(m for m in inside if not m.startswith(ALLOWED) and m != "tapdem.analysis")
    assert outside == [], f"{path.name} imports {outside}: analysis must not reach the figures, the run " \
                          "files, the simulation or the core (docs/architecture.md)"


def test_relative_imports_are_resolved(tmp_path):
    """The reader sees through ``from ..figures import x`` (the form the circle used to take)."""
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from ..figures import plot_fits\n    from .fits import LAWS\n")
    names = _imported_modules(p, "tapdem.analysis")
    assert "tapdem.figures.plot_fits" in names and "tapdem.analysis.fits.LAWS" in names

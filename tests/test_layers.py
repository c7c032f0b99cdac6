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


# ---------------------------------------------------------------------- the library apart from its studies

import tapdem.studies  # noqa: E402

PACKAGE = pathlib.Path(tapdem.__file__).parent
STUDY_FILES = sorted(pathlib.Path(tapdem.studies.__file__).parent.glob("*.py"))
#: the library: every module of tapdem but the studies and the command line, which dispatches to both
LIBRARY_FILES = sorted(p for p in PACKAGE.rglob("*.py")
                       if "studies" not in p.relative_to(PACKAGE).parts and p.name != "cli.py")


def _module_of(path: pathlib.Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_the_studies_are_found():
    assert {p.name for p in STUDY_FILES} >= {"reproduce.py", "census.py", "study.py", "study_thesis.py", "bench.py"}


@pytest.mark.parametrize("path", STUDY_FILES, ids=lambda p: p.name)
def test_a_study_uses_only_the_public_api_of_the_library(path):
    """A study imports no private name of the library (``_x``, a private module) and reaches into no
    object's private attribute; it may use its own package's names freely."""
    package = _module_of(path) if path.name == "__init__.py" else _module_of(path).rsplit(".", 1)[0]
    bad = []
    for m in sorted(_imported_modules(path, package)):
        if not (m == "tapdem" or m.startswith("tapdem.")) or m.startswith("tapdem.studies"):
            continue
        if any(part.startswith("_") and part != "__version__" for part in m.split(".")[1:]):
            bad.append(m)
    text = path.read_text()
    attrs = sorted(set(__import__("re").findall(r"\b(?!self\b|cls\b|f\b|fh\b|c\b|ens\b)[a-z]\w*\.(_[a-z]\w*)\(", text)))
    assert bad == [] and attrs == [], (f"{path.name} uses private names of the library: {bad + attrs}; give the "
                                       "library a public name for what the study needs")


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_the_library_never_imports_the_studies(path):
    package = _module_of(path) if path.name == "__init__.py" else _module_of(path).rsplit(".", 1)[0]
    studies = sorted(m for m in _imported_modules(path, package) if m.startswith("tapdem.studies"))
    assert studies == [], f"{path.relative_to(PACKAGE)} imports {studies}: the library must stand without its studies"


@pytest.mark.parametrize("path", STUDY_FILES, ids=lambda p: p.name)
def test_a_study_imports_only_modules_that_exist(path):
    """A relative import that names a library module as a sibling (``from .simulation import x`` in a
    study) resolves to a module that does not exist: caught here, not at the first call."""
    package = "tapdem.studies"
    own = {p.stem for p in STUDY_FILES}
    wrong = sorted(m for m in _imported_modules(path, package)
                   if m.startswith("tapdem.studies.") and m.split(".")[2] not in own)
    assert wrong == [], f"{path.name} imports {wrong}: no such module in tapdem.studies"

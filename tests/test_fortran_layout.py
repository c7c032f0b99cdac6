"""Layout of the Fortran core (docs/architecture.md, "Decisions of layout, and why"), read from the
sources: each contact law is defined once, in fortran/contact_law.f90, and both pair paths (the
fused kernel and the reference loop) and the walls call it; the thread count lives in one module
(tapdem_threads) that every parallel loop asks; every contact history lives in one module
(tapdem_contacts) that the table rebuild and the kernel both use; tapdem_neighbours does not use
the kernel.

That a law changed in contact_law.f90 changes both pair paths the same way is what
tests/test_kernel.py::test_fused_kernel_reproduces_the_reference_loop checks by running them: the
fused kernel against the reference loop from the same states, to 1e-11 of the largest force (the
two differ only by the roundings that the laws' ``fused`` argument selects). This file checks that
there is no second copy for such a change to miss.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

FORTRAN = Path(__file__).resolve().parents[1] / "fortran"
SOURCES = sorted(FORTRAN.glob("*.f90"))

#: the laws of tapdem_contact_law: each defined there only
LAWS = ("normal_force", "slip_increment", "tangential_axis", "walton_stiffness", "walton_stiffness_third",
        "tangential_update", "lever", "tangential_force", "cube_root")


def _code(path: Path) -> str:
    """The source without comments (a '!' outside a string starts one; '!$' OpenMP lines kept)."""
    out = []
    for line in path.read_text().splitlines():
        if line.lstrip().startswith("!$"):
            out.append(line)
            continue
        quote = None
        for k, c in enumerate(line):
            if quote:
                quote = None if c == quote else quote
            elif c in "'\"":
                quote = c
            elif c == "!":
                line = line[:k]
                break
        out.append(line)
    return "\n".join(out).lower()


CODE = {p.name: _code(p) for p in SOURCES}


def _uses(name: str) -> set[str]:
    return set(re.findall(r"^\s*use\s+(tapdem_\w+)", CODE[name], flags=re.M))


def _defines(name: str, proc: str) -> bool:
    return re.search(rf"^[^\n]*\b(?:subroutine|function)\s+{proc}\s*\(", CODE[name], flags=re.M) is not None


def _calls(name: str, proc: str) -> int:
    return len(re.findall(rf"(?:\bcall\s+{proc}\s*\(|[=(,*+-]\s*{proc}\s*\()", CODE[name]))


@pytest.mark.parametrize("law", LAWS)
def test_each_law_is_defined_once_in_contact_law(law):
    where = [name for name in CODE if _defines(name, law)]
    assert where == ["contact_law.f90"], f"{law} is defined in {where}"


def test_both_pair_paths_and_the_walls_call_the_laws():
    """The fused kernel calls every piece on its lanes; the reference pair loop and the walls
    (tapdem_forces) call the normal law, the slip, the tangential law and the lever; neither has a
    law of its own (no power of the stiffness, no cube root outside contact_law.f90)."""
    for law in ("normal_force", "slip_increment", "tangential_axis", "walton_stiffness", "walton_stiffness_third",
                "tangential_update", "lever"):
        assert _calls("pair_kernel.f90", law) >= 1, f"the fused kernel does not call {law}"
    for law in ("normal_force", "slip_increment", "tangential_force", "lever"):
        assert _calls("forces.f90", law) >= 2, f"the reference loop and the walls should both call {law}"
    for law in ("tangential_axis", "walton_stiffness", "tangential_update"):
        assert _calls("contact_law.f90", law) >= 1, f"tangential_force should compose {law}"
    for name in ("pair_kernel.f90", "forces.f90"):
        assert "**gexp" not in CODE[name].replace(" ", ""), f"{name} takes the stiffness's power itself"
        assert "magic" not in CODE[name], f"{name} has a cube root of its own"
        assert "real32" not in CODE[name], f"{name} has a single-precision path"


def test_the_thread_count_lives_in_tapdem_threads():
    owners = [name for name in CODE if re.search(r"::\s*omp_threads\b", CODE[name])]
    assert owners == ["threads.f90"]
    assert [name for name in CODE if _defines(name, "set_threads")] == ["threads.f90"]
    for name in ("pair_kernel.f90", "integ2.f90", "neighbours.f90"):
        assert "tapdem_threads" in _uses(name), name


def test_the_contact_histories_live_in_tapdem_contacts():
    """The pair and wall histories and the kernel's contact-ordered copy are declared in
    tapdem_contacts only; the neighbour rebuild and the kernel both use it, and it uses neither."""
    for var in ("h_dmax", "h_s", "h_tstar", "h_nold", "h_dir", "wh_dmax", "wh_s", "wh_tstar", "wh_nold", "wh_dir",
                "hc"):
        owners = [name for name in CODE if re.search(rf"allocatable[^:\n]*::[^\n]*\b{var}\(", CODE[name])]
        assert owners == ["contacts.f90"], (var, owners)
    assert "tapdem_contacts" in _uses("neighbours.f90") and "tapdem_contacts" in _uses("pair_kernel.f90")
    assert not _uses("contacts.f90") & {"tapdem_neighbours", "tapdem_pair_kernel", "tapdem_forces"}


def test_neighbours_does_not_use_the_kernel():
    assert "tapdem_pair_kernel" not in _uses("neighbours.f90")
    assert not _uses("threads.f90") - {"tapdem_kinds"}

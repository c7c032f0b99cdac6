"""The table of scene parameters (tapdem/_parameters.py) reaches every place a parameter lives:
the Fortran namelist reader (its known names and kinds, the copy into the scene, the getters, the
range checks), the fields of ``Scene`` and the tables of docs/inputs.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import tapdem
from tapdem import _backend
from tapdem import _parameters as table

REPO = Path(__file__).resolve().parents[1]
ROWS = table.PARAMETERS
#: the rows copied as they are into their field, but for a string with one word (no other value to set)
DIRECT = [p for p in ROWS if p.field and not p.derived and not p.group and not (p.kind == "s" and len(p.choices) < 2)]


def test_every_row_is_a_known_name_of_the_core_with_its_kind_and_role():
    core = {r: dict(_backend.names(r)) for r in "ugzx"}
    for r in "ugzx":
        assert set(core[r]) == {p.legacy for p in ROWS if p.role == r}, r
    for p in ROWS:
        assert core[p.role][p.legacy] == ("i" if p.kind == "b" else p.kind), p.legacy


def test_every_field_row_is_a_scene_field_with_the_table_default():
    fields = {f.name: f for f in dataclasses.fields(tapdem.Scene)}
    scene = tapdem.Scene()
    for p in ROWS:
        if not p.field:
            continue
        assert p.field_name in fields, p.legacy
        value = getattr(scene, p.field_name)
        assert (value[p.component] if p.component is not None else value) == p.default, p.legacy
    # FIELDS (the namelist write order) names every non-group field row by its legacy name
    written = {leg for f in tapdem.scene.FIELDS for leg in f.legacy}
    assert written == {p.legacy for p in ROWS if p.field and not p.group}


def _changed_value(p):
    """A valid value of the row that differs from its default."""
    if p.kind == "s":
        return f"'{p.choices[1][0]}'", p.choices[1][0]
    if p.kind == "b":
        return "1", True
    if p.kind == "i":
        return str(p.default + 1), p.default + 1
    if p.default == -1 and "-1" in p.rule:   # a sentinel default (-1: take another field's value)
        return "0.25", 0.25
    value = p.default * 1.01 if p.default else 1.0e-7
    return repr(value), value


#: rows valid only together with others: (text, value), the other records, the fields they change
COUPLED = {
    "contain": (("'cylinder'", "cylinder"), {"walls": "'solid'", "cylrad": "0.1"}, ("lateral_walls", "container_radius")),
    "cylrad": (("0.1", 0.1), {"walls": "'solid'", "contain": "'cylinder'"}, ("lateral_walls", "container")),
    "floorlat": (("'square'", "square"), {"rfloor": "0.01"}, ("floor_sphere_radius",)),
    "rfloor": (("0.01", 0.01), {"floorlat": "'square'"}, ("floor_lattice",)),
    "pfloor": (("0.03", 0.03), {"floorlat": "'square'", "rfloor": "0.01"}, ("floor_lattice", "floor_sphere_radius")),
    "pour": (("'grow'", "grow"), {"draddt": "50."}, ("growth_rate",)),
}


@pytest.mark.parametrize("p", DIRECT, ids=[p.legacy for p in DIRECT])
def test_each_direct_value_reaches_its_own_field(p):
    """A record of this name changes this field, and only this field (the generated copy and getter)."""
    text, expected = _changed_value(p)
    extra = COUPLED.get(p.legacy)
    if extra is not None:   # a value that is valid only with others (the cylinder)
        text, expected = extra[0]
    scene = tapdem.Scene.from_namelist_text(f"t\n\n&var {p.legacy} = {text} /\n"
                                            + "".join(f"&var {k} = {v} /\n" for k, v in (extra or ((), {}))[1].items()))
    got = getattr(scene, p.field_name)
    assert (got[p.component] if p.component is not None else got) == expected
    default = tapdem.Scene()
    differ = {f.name for f in dataclasses.fields(scene) if getattr(scene, f.name) != getattr(default, f.name)}
    if p.legacy == "ycell":  # xcell and zcell default to xyrat*ycell and zyrat*ycell
        assert differ == {"box"} and scene.box[0] == scene.box[2] == 0.25 * expected
    elif extra is not None:
        assert differ == {p.field_name} | set(extra[2])
    elif p.legacy == "frq":  # tbump defaults to 1/(2*frq)
        assert differ == {"tap_frequency", "tap_duration"} and scene.tap_duration == 0.5 / expected
    else:
        assert differ == {p.field_name}


SIMPLE = [p for p in ROWS if p.field and not p.group and p.rule in table.SIMPLE_RULES]
BAD = {"> 0": 0, ">= 0": -1, "in (0, 1]": 0, "in [0, 1)": 1, ">= 1": 0}


@pytest.mark.parametrize("p", SIMPLE, ids=[p.legacy for p in SIMPLE])
def test_each_simple_rule_is_checked_by_the_core(p):
    value = BAD[p.rule]
    kwargs = {p.field_name: value}
    if p.component is not None:
        box = list(getattr(tapdem.Scene(), p.field_name))
        box[p.component] = value
        kwargs = {p.field_name: tuple(box)}
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene(**kwargs)
    assert str(exc.value).startswith(f"{p.message_label}: must be {p.rule}"), str(exc.value)


def test_choices_of_the_table_are_the_python_words_and_codes():
    assert tapdem.scene.LATERAL_WALLS == tuple(c[0] for c in table.row("walls").choices)
    assert tapdem.scene.TAP_DIRECTIONS == tuple(c[0] for c in table.row("tapdir").choices)
    from tapdem.simulation import TAP_DIRECTION_CODES
    assert TAP_DIRECTION_CODES == {"vertical": 1, "horizontal": 2}
    for word in tapdem.scene.LATERAL_WALLS:
        assert tapdem.Scene(lateral_walls=word).lateral_walls == word


REMOVED = [(p, word, why) for p in ROWS for word, why in p.removed]


@pytest.mark.parametrize("p, word, why", REMOVED, ids=[f"{p.legacy}={w}" for p, w, _ in REMOVED])
def test_a_removed_word_is_refused_saying_why(p, word, why):
    """A word that was a choice once (law_precision = 'single', docs/model.md §10.2): Scene and the
    core's reader both refuse it naming the parameter and why it is gone, not as an unknown word."""
    message = f"{p.message_label}: {word!r} was {why}"
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene(**{p.field_name: word})
    assert str(exc.value) == message
    with pytest.raises(tapdem.InputError) as exc:
        tapdem.Scene.from_namelist_text(f"t\n\n&var {p.legacy} = '{word}' /\n")
    assert message in str(exc.value) and "line 3" in str(exc.value), str(exc.value)
    assert getattr(tapdem.Scene.from_namelist_text(f"t\n\n&var {p.legacy} = '{p.default}' /\n"), p.field_name) \
        == p.default


def test_docs_tables_are_up_to_date():
    """docs/inputs.md §2 is what `python python/tapdem/_parameters.py --docs docs/inputs.md` writes."""
    text = (REPO / "docs" / "inputs.md").read_text(encoding="utf-8")
    assert table.docs_with_tables(text) == text, "run: python python/tapdem/_parameters.py --docs docs/inputs.md"
    for p in ROWS:
        assert f"| `{p.legacy}" in text, p.legacy

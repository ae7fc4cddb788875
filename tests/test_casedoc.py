"""The generated files (the core's tables, docs/case-file.md, the parameter table of
docs/core-api.md) are what their generators write, and the Python schema agrees with the core's
parameter table on every key, default and bound."""

from __future__ import annotations

import math
import re

from conftest import ROOT
from rsmps import casedoc
from rsmps.case_schema import (
    ABSENT,
    ARRAY_SECTIONS,
    DERIVED,
    DOFS,
    DOFS_2D,
    HARMONIC,
    REQUIRED,
    SCHEMA,
    toml_value,
)

DOC = ROOT / "docs" / "case-file.md"
ROW = re.compile(
    r"^\| `(?P<key>[^`]+)` \| (?P<type>[^|]+) \| (?P<unit>[^|]+) \| (?P<default>.+?) \| "
)


def test_every_generated_file_is_what_its_generator_writes():
    for path, text in casedoc.generated().items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path} is out of date: run `python -m rsmps.casedoc` (make docs)"
        )


def test_the_schema_is_the_cores_parameter_table():
    """Every core parameter with a case-file section is a key of that section with the core's
    type, default, bounds and choices; a value at each side of each bound is taken or refused by
    both sides alike."""
    from rsmps import _rsmps

    params = [p for p in _rsmps.PARAMS if p["section"]]
    assert {p["key"] for p in params if p["section"] == "solver"} == set(SCHEMA["solver"])
    for p in params:
        key = SCHEMA[p["section"]][p["key"]]
        assert (key.type, key.unit, key.default, key.doc) == (
            p["type"],
            p["unit"],
            p["default"],
            p["doc"],
        ), p["key"]
        assert key.choices == (tuple(p["choices"]) or None), p["key"]
        if p["type"] not in ("float", "int"):
            continue
        for edge, inclusive in ((p["low"], p["low_inclusive"]), (p["high"], p["high_inclusive"])):
            if math.isfinite(edge):
                assert key.range.contains(edge) == inclusive, (p["key"], edge)
        for x in (math.nan, math.inf, -math.inf):
            assert not key.range.contains(x), (p["key"], x)
    assert [d["name"] for d in _rsmps.DOFS] == list(DOFS)
    assert [d["name"] for d in _rsmps.DOFS if d["in_2d"]] == list(DOFS_2D)


def _rows(text: str) -> dict[str, dict[str, str]]:
    return {
        m["key"]: {k: m[k].strip() for k in ("type", "unit", "default")}
        for line in text.splitlines()
        if (m := ROW.match(line))
    }


def _expected_default(default: object) -> str:
    marks = {id(REQUIRED): "*required*", id(DERIVED): "*derived*", id(ABSENT): "*absent*"}
    return marks.get(id(default), f"`{toml_value(default)}`")


def test_every_key_is_documented_with_type_unit_and_default():
    rows = _rows(casedoc.markdown())
    expected = {}
    for section, keys in SCHEMA.items():
        prefix = f"{section}[i]." if section in ARRAY_SECTIONS else f"{section}."
        expected.update({prefix + name: key for name, key in keys.items()})
        assert (f"## `[[{section}]]`" if section in ARRAY_SECTIONS else f"## `[{section}]`") in (
            casedoc.markdown()
        )
    expected.update({f"motion.<dof>.{name}": key for name, key in HARMONIC.items()})
    assert set(rows) == set(expected)
    for name, key in expected.items():
        row = rows[name]
        assert row["unit"] == (key.unit or "-"), name
        assert row["default"] == _expected_default(key.default), name
        assert row["type"] == casedoc.TYPES[key.type], name


def test_check_mode_fails_on_a_stale_file(tmp_path, capsys, monkeypatch):
    stale = tmp_path / "case-file.md"
    stale.write_text(casedoc.markdown().replace("`2.1`", "`2.2`"), encoding="utf-8")
    generated = {stale: casedoc.markdown()}
    monkeypatch.setattr(casedoc, "generated", lambda: generated)
    assert casedoc.main(["--check"]) == 1
    assert "out of date" in capsys.readouterr().err
    assert casedoc.main([]) == 0
    assert casedoc.main(["--check"]) == 0

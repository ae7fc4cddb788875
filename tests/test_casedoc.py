"""docs/case-file.md is generated from the schema and may not drift from it."""

from __future__ import annotations

import re

from conftest import ROOT
from rsmps import casedoc
from rsmps.case_schema import (
    ABSENT,
    ARRAY_SECTIONS,
    DERIVED,
    HARMONIC,
    REQUIRED,
    SCHEMA,
    toml_value,
)

DOC = ROOT / "docs" / "case-file.md"
ROW = re.compile(
    r"^\| `(?P<key>[^`]+)` \| (?P<type>[^|]+) \| (?P<unit>[^|]+) \| (?P<default>.+?) \| "
)


def test_case_file_doc_is_what_the_generator_writes():
    assert DOC.read_text(encoding="utf-8") == casedoc.markdown(), (
        "docs/case-file.md is out of date: run `python -m rsmps.casedoc docs/case-file.md` "
        "(make docs)"
    )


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


def test_check_mode_fails_on_a_stale_file(tmp_path, capsys):
    good = tmp_path / "good.md"
    assert casedoc.main([str(good)]) == 0
    assert casedoc.main(["--check", str(good)]) == 0
    stale = tmp_path / "stale.md"
    stale.write_text(good.read_text(encoding="utf-8").replace("`2.1`", "`2.2`"), encoding="utf-8")
    assert casedoc.main(["--check", str(stale)]) == 1
    assert "out of date" in capsys.readouterr().err

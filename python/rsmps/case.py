"""Case files: `load_case` reads one, applies the overrides and returns the resolved `Case`.

A case file is TOML with the sections of `rsmps.case_schema.SCHEMA` (docs/case-file.md). Every
key has a type, a unit, a default and a range; an unknown key, a wrong type or a value out of
range is a `CaseError` naming the file, the dotted key and the value, raised before any heavy
work. Coordinates are in the tank frame: origin at the centre of the tank bottom, 3D (x, y, z)
with z up, 2D (x, z).

`load_case(path, spacing=0.01, end=1.0)` overrides keys by their (unique) short name;
`load_case(path, set={"time.end": 1.0})` overrides by dotted name. Overrides are validated
exactly like the file.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rsmps.case_model import Case
from rsmps.case_placement import (
    check_particle_count,
    place_fluid,
    place_obstacles,
    place_probes,
    tank_lattice,
)
from rsmps.case_schema import ARRAY_SECTIONS, HARMONIC, SCHEMA, TABLE_COLUMNS, short_value
from rsmps.case_validation import CASE_FILE_MAX_BYTES, Validator, read_input_file
from rsmps.errors import CaseError
from rsmps.motion_table import read_motion


def _short_names() -> dict[str, str]:
    """Short override name -> dotted key, for the keys whose name is unique across sections."""
    seen: dict[str, list[str]] = {}
    for section, keys in SCHEMA.items():
        if section in ARRAY_SECTIONS:
            continue
        for name in keys:
            seen.setdefault(name, []).append(f"{section}.{name}")
    return {name: dotted[0] for name, dotted in seen.items() if len(dotted) == 1}


SHORT_NAMES: dict[str, str] = _short_names()


def load_case(path: str | Path, *, set: Mapping[str, Any] | None = None, **overrides: Any) -> Case:
    """Read, validate and resolve the case file at `path`.

    `overrides` replace keys by short name (`spacing=0.01`, `end=1.0`; see `SHORT_NAMES`),
    `set` by dotted name (`{"time.end": 1.0}`); a value of None leaves the key alone. Raises
    `CaseError` for any invalid content and `OSError` when the file cannot be read.
    """
    path_of_file = Path(path)
    label = str(path_of_file)
    try:
        data = read_input_file(path_of_file, CASE_FILE_MAX_BYTES)
        text = data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as e:
        raise CaseError(f"{label}: not a text file in UTF-8 (byte {e.start}): {e.reason}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{label}: invalid TOML: {e}") from None
    except RecursionError:
        raise CaseError(f"{label}: invalid TOML: arrays or tables nested too deeply") from None

    dotted: dict[str, Any] = {}
    for name, value in overrides.items():
        if name not in SHORT_NAMES:
            allowed = ", ".join(sorted(SHORT_NAMES))
            raise CaseError(f"{label}: unknown override {name!r}; allowed: {allowed}")
        if value is not None:
            dotted[SHORT_NAMES[name]] = value
    for key, value in (set or {}).items():
        if value is not None:
            dotted[key] = value
    raw = copy.deepcopy(raw)
    overridden = []
    for key, value in dotted.items():
        where = _override_path(label, key, value)
        _apply_override(label, raw, where, value)
        overridden.append(_dotted(where))
    return _resolve(Validator(label, path_of_file, frozenset(overridden)), raw)


def _resolve(v: Validator, raw: dict[str, Any]) -> Case:
    """The raw TOML dict as a `Case`, or the `CaseError` of its first problem: the sections in
    the order each needs the ones before it, the particle counts last."""
    head = v.head(raw)
    tank = v.tank(raw.get("tank", {}))
    spacing = v.spacing(raw.get("particles", {}))
    time = v.time(raw.get("time", {}))
    solver = v.solver(raw.get("solver", {}))
    fluid = place_fluid(v, raw.get("fluid", {}), tank)
    output = v.output(raw.get("output", {}), time)
    lattice = tank_lattice(v, tank, spacing, solver.re_number_density)
    obstacles = place_obstacles(v, raw.get("obstacles", []), tank, lattice)
    motion = read_motion(v, raw["motion"], time) if "motion" in raw else None
    probes = place_probes(v, raw.get("probes", []), lattice, obstacles)
    case = Case(
        path=v.path,
        name=head["name"],
        dimension=v.dim,
        description=head["description"],
        source=head["source"],
        tank=tank,
        fluid=fluid,
        spacing=spacing,
        time=time,
        solver=solver,
        probes=probes,
        output=output,
        motion=motion,
        obstacles=obstacles,
    )
    check_particle_count(v, case)
    return case


_INDEXED = re.compile(r"([a-z_]+)\[(\d+)\]")
"""`probes[0]`: one table of an array section."""


def _dotted(path: list[str | int]) -> str:
    """The dotted name of an override path, as the validator names keys: probes[0].radius."""
    out = str(path[0])
    for part in path[1:]:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def _override_path(label: str, key: str, value: Any) -> list[str | int]:
    """The path into the raw TOML dict of the dotted `key`; CaseError naming it if unknown."""

    def unknown(problem: str) -> CaseError:
        return CaseError(f"{label}: cannot override {key!r} (= {short_value(value)}): {problem}")

    head, *rest = key.split(".")
    m = _INDEXED.fullmatch(head)
    if m is not None and m.group(1) in ARRAY_SECTIONS:
        section, path = m.group(1), [m.group(1), int(m.group(2))]
    elif head in SCHEMA and head not in ARRAY_SECTIONS:
        section, path = head, [head]
    elif head in ARRAY_SECTIONS:
        raise unknown(f"name one table of the array, e.g. {head}[0].{next(iter(SCHEMA[head]))}")
    else:
        sections = ", ".join(s + ("[i]" if s in ARRAY_SECTIONS else "") for s in SCHEMA)
        raise unknown(f"no section {head!r}; sections: {sections}")
    keys = SCHEMA[section]
    if not rest or rest[0] not in keys:
        what = f"no key {rest[0]!r} in [{section}]" if rest else "name a key"
        raise unknown(f"{what}; its keys: " + ", ".join(keys))
    name, *sub = rest
    kind = keys[name].type
    if sub:
        allowed: tuple[str, ...] = ()
        if kind == "harmonic":
            allowed = tuple(HARMONIC)
        elif kind in ("columns", "scales"):
            allowed = TABLE_COLUMNS
        if not allowed:
            raise unknown(f"{section}.{name} is not a table")
        if len(sub) > 1 or sub[0] not in allowed:
            raise unknown(f"{section}.{name} has the keys " + ", ".join(allowed))
    return path + rest


def _apply_override(label: str, raw: dict[str, Any], path: list[str | int], value: Any) -> None:
    """Set `value` at `path` in the raw TOML dict, creating the tables on the way."""
    node: Any = raw
    for i, part in enumerate(path[:-1]):
        where = _dotted(path[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                count = len(node) if isinstance(node, list) else 0
                raise CaseError(
                    f"{label}: cannot override {_dotted(path)!r}: the case has {count} "
                    f"[[{path[0]}]] tables"
                )
            node = node[part]
        else:
            default: Any = [] if i == 0 and isinstance(path[1], int) else {}
            node = node.setdefault(part, default)
        if isinstance(path[i + 1], str) and not isinstance(node, dict):
            raise CaseError(
                f"{label}: {where} = {short_value(node)}: expected a table to override in"
            )
    node[path[-1]] = value

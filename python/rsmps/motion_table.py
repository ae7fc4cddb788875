"""The tank's motion, `[motion]`: the harmonic degrees of freedom (`Validator.harmonic`) and a
motion read from a CSV file (`table = ...`): columns t, x, y, z, roll, pitch, yaw (renamed by
`table_columns`, scaled by `table_scale`), time strictly increasing and covering [0, time.end].
Errors name the file, the row, the column and the value.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from rsmps.case_model import Motion, MotionTable, Time
from rsmps.case_schema import (
    DATA_ENV,
    DOFS,
    DOFS_2D,
    SCHEMA,
    TABLE_COLUMNS,
    TABLE_COLUMNS_2D,
    default_data_dir,
    toml_key,
    toml_value,
)
from rsmps.case_validation import MOTION_TABLE_MAX_BYTES, Validator, read_input_file
from rsmps.errors import CaseError


def read_motion(v: Validator, table: Any, time: Time) -> Motion | None:
    """The `[motion]` section: its harmonics, its table and the pivot; None when it moves
    nothing."""
    if not isinstance(table, dict):
        raise v.fail("motion", table, "expected a table [motion]")
    v.check_keys("motion", table, SCHEMA["motion"])
    dofs = DOFS if v.dim == 3 else DOFS_2D
    harmonics = []
    for dof in DOFS:
        if dof not in table:
            continue
        if dof not in dofs:
            raise v.fail(
                f"motion.{dof}",
                table[dof],
                "not available in a 2D case (x, z): use " + ", ".join(dofs),
            )
        harmonics.append(v.harmonic(dof, table[dof]))
    pivot = v.vector("motion.pivot", table["pivot"]) if "pivot" in table else (0.0,) * v.dim
    motion_table = None
    if "table" in table:
        motion_table = read_motion_table(v, table, time)
    else:
        for key in ("table_columns", "table_scale"):
            if key in table:
                raise v.fail(f"motion.{key}", table[key], "needs motion.table")
    if not harmonics and motion_table is None:
        return None
    return Motion(tuple(harmonics), motion_table, pivot)


def table_path(v: Validator, value: str) -> Path:
    """The file `motion.table` names: relative to the case file, ${RSMPS_DATA} expanded."""
    prefix = "${" + DATA_ENV + "}"
    if value.startswith(prefix):
        root = os.environ.get(DATA_ENV) or default_data_dir()
        if root is None:
            raise v.fail(
                "motion.table",
                value,
                f"{DATA_ENV} is not set and this rsmps is installed outside a checkout (no "
                f"../shared/data beside it): set {DATA_ENV} to the reference-data folder",
            )
        value = str(root) + value[len(prefix) :]
    elif "${" in value:
        raise v.fail("motion.table", value, f"only a leading {prefix} is expanded in the path")
    try:
        path = Path(value).expanduser()
    except RuntimeError as e:  # ~user with no such user
        raise v.fail("motion.table", value, str(e)) from None
    return path if path.is_absolute() else v.path.parent / path


def read_motion_table(v: Validator, table: dict[str, Any], time: Time) -> MotionTable:
    """The `[motion]` table's CSV file, read and checked (time strictly increasing)."""
    file = table["table"]
    if not isinstance(file, str):
        raise v.fail("motion.table", file, "expected a string (a CSV file's path)")
    path = table_path(v, file)
    names = TABLE_COLUMNS if v.dim == 3 else TABLE_COLUMNS_2D
    mapping: dict[str, str] = {}
    for key in ("table_columns", "table_scale"):
        given = table.get(key, {})
        if not isinstance(given, dict):
            raise v.fail(f"motion.{key}", given, "expected an inline table { t = ..., ... }")
        for name in given:
            if name not in names:
                raise CaseError(
                    f"{v.label}: unknown column motion.{key}.{toml_key(name)}; "
                    f"allowed in {v.dim}D: " + ", ".join(names)
                )
    for name, column in table.get("table_columns", {}).items():
        if not isinstance(column, str):
            raise v.fail(f"motion.table_columns.{name}", column, "expected a string")
        mapping[name] = column
    scale = {
        name: v.number(f"motion.table_scale.{name}", x, None)
        for name, x in table.get("table_scale", {}).items()
    }
    try:
        text = read_input_file(path, MOTION_TABLE_MAX_BYTES).decode("utf-8")
        rows = [
            (line, row)
            for line, row in enumerate(csv.reader(io.StringIO(text, newline="")), start=1)
            if row and not row[0].lstrip().startswith("#")
        ]
    except CaseError as e:
        raise v.fail("motion.table", file, str(e)) from None
    except OSError as e:
        raise v.fail("motion.table", file, f"cannot read {path}: {e.strerror}") from None
    except (ValueError, csv.Error) as e:  # not UTF-8, a NUL byte, an oversized field
        raise v.fail("motion.table", file, f"cannot read {path} as CSV: {e}") from None
    where = f"motion.table {path}"
    if not rows:
        raise CaseError(f"{v.label}: {where}: empty file (expected a header row)")
    header = [h.strip() for h in rows[0][1]]
    used = set(mapping.values())
    for name in names:
        if name not in mapping and name in header and name not in used:
            mapping[name] = name
    for name, column in mapping.items():
        if column not in header:
            raise v.fail(
                f"motion.table_columns.{name}",
                column,
                f"no such column in {path}; its columns: " + ", ".join(map(toml_key, header)),
            )
    if "t" not in mapping:
        raise CaseError(
            f"{v.label}: {where}: no time column: name one t or map it with "
            f'motion.table_columns = {{ t = "..." }}; its columns: '
            + ", ".join(map(toml_key, header))
        )
    if len(mapping) < 2:
        raise CaseError(
            f"{v.label}: {where}: no motion column ({', '.join(names[1:])}) besides t; "
            "its columns: " + ", ".join(map(toml_key, header))
        )
    for name in scale:
        if name not in mapping:
            raise v.fail(
                f"motion.table_scale.{name}", scale[name], f"the table has no column {name}"
            )
    order = [n for n in names if n in mapping]
    index = {n: header.index(mapping[n]) for n in order}
    values = np.empty((len(rows) - 1, len(order)))
    for r, (line, row) in enumerate(rows[1:]):
        for c, name in enumerate(order):
            cell = row[index[name]].strip() if index[name] < len(row) else ""
            try:
                x = float(cell)
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise CaseError(
                    f"{v.label}: {where}: row {r + 1} (line {line}), column "
                    f"{mapping[name]!r} = {cell!r}: expected a finite number"
                )
            values[r, c] = x
    if len(values) < 2:
        raise CaseError(f"{v.label}: {where}: {len(values)} rows, at least 2 are needed")
    data = {
        name: np.ascontiguousarray(values[:, c]) * scale.get(name, 1.0)
        for c, name in enumerate(order)
    }
    t = data["t"]
    bad = np.nonzero(np.diff(t) <= 0.0)[0]
    if len(bad):
        r = int(bad[0]) + 1
        raise CaseError(
            f"{v.label}: {where}: time not strictly increasing at row {r + 1} "
            f"(line {rows[r + 1][0]}): t = {float(t[r])!r} s after {float(t[r - 1])!r} s"
        )
    if t[0] > 0.0 or t[-1] < time.end:
        raise v.fail(
            "motion.table",
            file,
            f"the table covers t = {float(t[0])!r} to {float(t[-1])!r} s, the run needs [0, "
            f"time.end = {toml_value(time.end)}] s",
        )
    return MotionTable(
        file=file,
        path=path,
        columns=tuple((n, mapping[n]) for n in order),
        scale=tuple(scale.items()),
        data=data,
    )

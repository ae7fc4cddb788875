"""Fuzzing the case loader and `rsmps info` with malformed case files (hypothesis).

Random tables, keys, values and types grafted onto a valid case, truncated or corrupted TOML,
units written into numbers, negative and huge sizes: `load_case` either returns a `Case` or
raises `CaseError`; `rsmps info` (in-process, `cli.main`) exits 0, or 2 with one line
`rsmps: error: ...`, and never prints a traceback. The memory limit is lowered to a few
thousand particles so that a case that does load builds its tank in milliseconds. The kinds of
input that need a message of their own have a test each in tests/test_case.py.

The API's array inputs too: `Simulation(positions, velocities, kind, params, domain_min,
domain_max)` with random shapes, dtypes, lengths, non-finite values, kinds and domains either
constructs or raises a documented exception (not marked heavy: a few particles each, under a
second in all).
"""

from __future__ import annotations

import copy
import io
import json
import math
import os
import warnings
from contextlib import redirect_stderr, redirect_stdout
from datetime import timedelta
from typing import Any

import pytest

hypothesis = pytest.importorskip(
    "hypothesis", reason="hypothesis is needed: pip install hypothesis"
)
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rsmps import cli  # noqa: E402
from rsmps.case import load_case  # noqa: E402
from rsmps.case_schema import DOFS, HARMONIC, SCHEMA  # noqa: E402
from rsmps.errors import CaseError  # noqa: E402

MAX_PARTICLES = 4000
"""The memory limit of these tests, in particles (1024 B each)."""

BASE = {
    2: {
        "case": {"name": "fuzz 2d", "dimension": 2},
        "tank": {"size": [0.4, 0.3], "closed": True},
        "fluid": {"depth": 0.1},
        "particles": {"spacing": 0.02},
        "time": {"end": 0.1},
        "motion": {"sway": {"amplitude": 0.01, "omega": 5.0}},
        "probes": [
            {"name": "P1", "kind": "pressure", "position": [-0.2, 0.05]},
            {"name": "W1", "kind": "elevation", "position": [0.1]},
        ],
    },
    3: {
        "case": {"name": "fuzz 3d", "dimension": 3},
        "tank": {"size": [0.2, 0.1, 0.15]},
        "fluid": {"blocks": [{"min": [-0.1, -0.05, 0.0], "max": [0.0, 0.05, 0.1]}]},
        "particles": {"spacing": 0.02},
        "time": {"step": 1e-3, "end": 0.1},
        "obstacles": [{"min": [0.04, -0.02, 0.0], "max": [0.08, 0.02, 0.04]}],
        "probes": [{"name": "F", "kind": "force", "wall": "x+"}],
    },
}

KEY_NAMES = sorted({k for keys in SCHEMA.values() for k in keys} | set(HARMONIC) | {"min", "max"})

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e300, -1e-300, 5e-324, 2**63 - 1, 0.02, 0.5, 3]),
    st.text(max_size=6),
    st.sampled_from(["0.5 m", "10 mm", "5 rad/s", "90 deg", "x+", "pressure", "sum", ""]),
    # motion.table paths: the case file itself, a folder, a NUL, an unknown user, no file
    st.sampled_from(["case.toml", ".", "a\x00b.csv", "~nobody_rsmps/t.csv", "${RSMPS_DATA}/x"]),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from(KEY_NAMES) | st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)
sections = st.sampled_from([*SCHEMA, *SCHEMA, "bogus", "Case"])
keys = st.sampled_from([*KEY_NAMES, "zzz", "sway", "pivot"]) | st.text(min_size=1, max_size=5)


def _q(text: str) -> str:
    """A TOML basic string (JSON's escapes, but astral characters written as they are: TOML
    has no surrogate pairs)."""
    return json.dumps(text, ensure_ascii=False)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _q(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_q(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(data: dict[str, Any]) -> str:
    """TOML text of `data`: root values first, then tables, then arrays of tables."""
    root = [f"{_q(k)} = {_toml_value(v)}" for k, v in data.items() if not _is_table(v)]
    out = [*root, ""]
    for name, v in data.items():
        if isinstance(v, dict):
            out += [
                f"[{_q(name)}]",
                *(f"{_q(k)} = {_toml_value(x)}" for k, x in v.items()),
                "",
            ]
        elif _is_array_of_tables(v):
            for item in v:
                out += [f"[[{_q(name)}]]"]
                out += [f"{_q(k)} = {_toml_value(x)}" for k, x in item.items()] + [""]
    return "\n".join(out)


def _is_array_of_tables(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _is_table(v: Any) -> bool:
    return isinstance(v, dict) or _is_array_of_tables(v)


@st.composite
def case_texts(draw: st.DrawFn) -> str:
    """A valid case, mutated: keys set to random values, keys and tables deleted, added or
    replaced; then possibly truncated or corrupted as text."""
    data = copy.deepcopy(BASE[draw(st.sampled_from([2, 3]))])
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["set", "set", "set", "delete", "replace section", "add item"]))
        section = draw(sections)
        if op == "replace section":
            data[section] = draw(values)
        elif op == "delete":
            data.pop(section, None) if draw(st.booleans()) else _pop_key(data, section, draw(keys))
        elif op == "add item" and isinstance(data.get(section), list):
            data[section].append(draw(st.dictionaries(keys, values, max_size=4)))
        else:
            table = data.get(section)
            if isinstance(table, list) and table and isinstance(table[0], dict):
                table = table[draw(st.integers(0, len(table) - 1))]
            if not isinstance(table, dict):
                table = data[section] = {}
            # mostly a key the section has, so that validation goes past the key check
            known = list(SCHEMA.get(section, {}))
            key = draw(st.sampled_from(known)) if known and draw(st.integers(0, 3)) else draw(keys)
            if section == "motion" and key in DOFS and draw(st.booleans()):
                table[key] = draw(st.dictionaries(st.sampled_from(list(HARMONIC)), scalars))
            else:
                table[key] = draw(values)
    text = to_toml(data)
    corrupt = draw(st.sampled_from(["none", "none", "none", "none", "none", "truncate", "insert"]))
    if corrupt == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif corrupt == "insert":
        at = draw(st.integers(0, len(text)))
        text = (
            text[:at]
            + draw(st.sampled_from(["[", "]", "=", '"', "\n[x", "{", ",", "\x00"]))
            + text[at:]
        )
    return text


def _pop_key(data: dict[str, Any], section: str, key: str) -> None:
    table = data.get(section)
    if isinstance(table, dict):
        table.pop(key, None)


FUZZ = settings(
    max_examples=200,
    # CI (CI=true) replays the same examples every run, so a landing is not blocked by a new
    # find in unrelated work; developers' runs explore new examples each time.
    derandomize=os.environ.get("CI") == "true",
    deadline=timedelta(seconds=5),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _info(path: str, *extra: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    shown = warnings.showwarning
    try:
        with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
            code = cli.main(["info", path, *extra])
    finally:
        warnings.showwarning = shown
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def small_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("rsmps.case_schema.MAX_MEMORY_BYTES", MAX_PARTICLES * 1024)


@pytest.mark.heavy
@FUZZ
@given(text=case_texts())
def test_malformed_case_files_give_case_errors_only(tmp_path_factory, small_memory, text):
    path = tmp_path_factory.mktemp("fuzz") / "case.toml"
    path.write_text(text, encoding="utf-8")
    try:
        load_case(path)
        loaded = True
        event("loaded")
    except CaseError as e:
        loaded = False
        assert str(e).startswith(f"{path}: ") and "\n" not in str(e)
        event("CaseError: " + " ".join(str(e)[len(str(path)) + 2 :].split()[:2]))
    code, out, err = _info(str(path))
    assert "Traceback" not in out + err
    errors = [line for line in err.splitlines() if not line.startswith("rsmps: warning: ")]
    if code == 0:
        assert loaded and "particles  " in out
    else:
        assert code == 2, err
        assert len(errors) == 1 and errors[0].startswith("rsmps: error: "), err


@pytest.mark.heavy
@FUZZ
@given(
    dim=st.sampled_from([2, 3]),
    key=st.sampled_from(
        [
            "time.end",
            "tank.size",
            "particles.spacing",
            "fluid.depth",
            "motion.sway.amplitude",
            "motion.sway",
            "probes[0].position",
            "probes[5].radius",
            "solver.pcg_max_iterations",
            "output.snapshot_interval",
            "case.dimension",
        ]
    )
    | st.text(max_size=12),
    value=st.text(max_size=12) | st.sampled_from(["-1", "1e400", "[1e300, 1e300]", "{ a = 1 }"]),
)
def test_random_set_overrides_give_case_errors_only(
    tmp_path_factory, small_memory, dim, key, value
):
    path = tmp_path_factory.mktemp("fuzz") / "case.toml"
    path.write_text(to_toml(BASE[dim]), encoding="utf-8")
    code, out, err = _info(str(path), "--set", f"{key}={value}")
    assert "Traceback" not in out + err
    errors = [line for line in err.splitlines() if not line.startswith("rsmps: warning: ")]
    assert code == 0 or (code == 2 and len(errors) == 1 and errors[0].startswith("rsmps: error: "))


ARRAY_DTYPES = ["float64", "float32", "int64", "uint8", "int8", "bool", "complex128", "U3", "O"]
"""What an array argument of `Simulation(...)` may be given as: the right dtype, one numpy
converts from or not, and ones it refuses."""
API_FUZZ = settings(
    max_examples=60,
    derandomize=os.environ.get("CI") == "true",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def simulation_arguments(draw: st.DrawFn) -> tuple[Any, ...]:
    """The arguments of `Simulation(positions, velocities, kind, params, domain_min,
    domain_max)`: a few particles in a 0.2 m box, and in most draws one argument changed in
    some of: shape, length, dtype, NaN, inf or far-out values, kinds out of range, a bad
    parameter, a domain empty, inverted, huge or of another dimension."""
    import numpy as np

    changed = draw(st.sampled_from(["none", "positions", "velocities", "kind", "params", "domain"]))

    def odd_argument(argument: str) -> bool:
        return argument == changed and draw(st.booleans())

    dim = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(0, 6))
    inside = st.floats(0.0, 0.2)
    far = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 1e300, -0.0, 5e-324])

    def array(name: str, columns: int | None, element: st.SearchStrategy[Any], dtype: str) -> Any:
        def odd() -> bool:
            return odd_argument(name)

        rows = draw(st.sampled_from([n + 1, max(n - 1, 0), 0])) if odd() else n
        shape: tuple[int, ...] = (rows,) if columns is None else (rows, columns)
        if odd():
            shape = draw(st.sampled_from([(rows,), (rows, dim, 1), (), (rows, 0), (rows, 4)]))
        values = draw(
            st.lists(
                element | far if odd() else element,
                min_size=math.prod(shape),
                max_size=math.prod(shape),
            )
        )
        if odd():
            dtype = draw(st.sampled_from(ARRAY_DTYPES))
        try:
            return np.array(values, dtype=object).reshape(shape).astype(dtype)
        except (TypeError, ValueError, OverflowError):
            return values  # a plain list: what numpy cannot convert

    positions = array("positions", dim, inside, "float64")
    velocities = array("velocities", dim, st.floats(-1.0, 1.0), "float64")
    kinds = st.integers(0, 2)
    if odd_argument("kind"):
        kinds |= st.sampled_from([3, 4, 255])
    kind = array("kind", None, kinds, "uint8")
    params: dict[str, Any] = {
        "spacing": 0.02,
        "time_step": 1e-3,
        "gravity": [0.0] * (dim - 1) + [-9.81],
    }
    if odd_argument("params"):
        key = draw(st.sampled_from(["spacing", "time_step", "gravity", "density", "bogus"]))
        params[key] = draw(scalars | st.lists(inside | far, max_size=4))
    lo, hi = [-0.05] * dim, [0.25] * dim
    if odd_argument("domain"):
        side = st.lists(inside | far | st.sampled_from([0.3, -1e12, 1e12]), max_size=4)
        lo, hi = draw(st.sampled_from([lo, hi, []]) | side), draw(st.sampled_from([hi, lo]) | side)
    return positions, velocities, kind, params, lo, hi


@API_FUZZ
@given(args=simulation_arguments())
def test_random_simulation_arrays_construct_or_raise_documented_errors(args):
    """`Simulation(...)` on random shapes, dtypes, lengths, non-finite values, kinds and
    domains: it constructs, or raises an `RsmpsError` (`CaseError` for the input), or numpy's
    and PyO3's own `TypeError`/`ValueError` for an argument of the wrong type; never anything
    else (PyO3's PanicException is not an `Exception`), never a crash."""
    from rsmps import _rsmps
    from rsmps.errors import RsmpsError

    try:
        sim = _rsmps.Simulation(*args, threads=1)
    except (RsmpsError, TypeError, ValueError) as e:
        event(f"{type(e).__name__}: {' '.join(str(e).split()[:2])}")
    else:
        event("constructed")
        assert sim.n_particles == len(args[0]) and sim.dimension == len(args[4])

"""The Rust extension `rsmps._rsmps`, imported when first needed, so that the pure-Python parts
(case files, geometry, output) work before it is built."""

from __future__ import annotations

from typing import Any

from rsmps.errors import RsmpsError


def extension() -> Any:
    """The module `rsmps._rsmps`; `RsmpsError` saying how to build it when it is not built."""
    try:
        from rsmps import _rsmps
    except ImportError as e:
        raise RsmpsError(
            f"the Rust extension rsmps._rsmps is not built ({e}); run `make dev`"
        ) from e
    return _rsmps

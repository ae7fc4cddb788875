"""The installed package version, from the package metadata (pyproject.toml)."""

from __future__ import annotations

from importlib import metadata

try:
    __version__: str = metadata.version("rsmps")
except metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "unknown"

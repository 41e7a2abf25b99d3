"""The installed program's version, for every command's ``--version`` (standard library only:
``omni-inventory`` runs before the package is installed)."""

from __future__ import annotations

import argparse
from importlib import metadata

DISTRIBUTION = "omniformation"


def version() -> str:
    """The installed distribution's version ("not installed": run from a source tree)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "not installed"


def add_version_option(parser: argparse.ArgumentParser) -> None:
    """``--version``: "PROG VERSION" on standard output, exit 0."""
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")

"""JSON Schema of every configuration file, for editors: ``omni-fleet schema [KIND] [--out DIR]``.

Each file kind's schema is generated from the msgspec Struct that decodes it (its keys, types,
bounds, defaults and descriptions), so what an editor checks is what the robot checks; the
cross-key checks (a formation on its path, δ's bounds, condition (12)) are left to the robot.
``docs/schema/`` holds them as shipped (``python -m tools.schema --out docs/schema`` writes them;
a test keeps them current). Editors with a TOML language server (Taplo, VS Code's Even Better
TOML) take a first-line comment ``#:schema PATH-OR-URL`` in the file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path as FilePath
from typing import Any

from robot_agent.config.formation_file import FormationTable
from robot_agent.config.path_file import PathTable
from robot_agent.config.schemas import CameraFile, FieldFile, FleetFile, RobotFile, StationFile
from robot_agent.config.toml_reader import json_schema
from tools.scenario import ScenarioFile

SCHEMAS: dict[str, tuple[type, str]] = {
    "robot": (RobotFile, "a robot file of omniformation (omni-agent --config)"),
    "station": (StationFile, "an operator station's file (omni-fleet --config)"),
    "fleet": (FleetFile, "a fleet file: the path, formation, safety and network every robot shares"),
    "path": (PathTable, "a path file (robot_agent.config.path_file)"),
    "formation": (FormationTable, "a formation file (robot_agent.config.formation_file)"),
    "scenario": (ScenarioFile, "a scenario file of omni-sim --scenario"),
    "camera": (CameraFile, "a camera file, as omni-calibrate camera writes it"),
    "field": (FieldFile, "a field file: the lines the cameras see"),
}
"""Every configuration file kind: its Struct and a description."""


def schema_document(kind: str) -> dict[str, Any]:
    """The JSON Schema of ``kind`` (a key of :data:`SCHEMAS`)."""
    schema, description = SCHEMAS[kind]
    return json_schema(schema, f"omniformation {kind} file", description)


def schema_text(kind: str) -> str:
    """The JSON Schema of ``kind`` as indented JSON text."""
    return json.dumps(schema_document(kind), indent=2, ensure_ascii=False) + "\n"


def write_schemas(folder: FilePath) -> list[FilePath]:
    """``KIND.schema.json`` in ``folder`` for every kind; the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for kind in SCHEMAS:
        file = folder / f"{kind}.schema.json"
        file.write_text(schema_text(kind), encoding="utf-8")
        written.append(file)
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "kind", nargs="?", choices=tuple(SCHEMAS), help="one file kind to print (default: all, with --out)"
    )
    parser.add_argument(
        "--out", type=FilePath, help="write KIND.schema.json of every kind into this folder (default: print one)"
    )


def run(args: argparse.Namespace, program: str) -> int:
    """Print one schema, or write them all with ``--out``; 2 when neither is asked."""
    if args.out is not None:
        for file in write_schemas(args.out):
            print(f"wrote {file}")
        return 0
    if args.kind is None:
        print(f"{program}: name a file kind ({', '.join(SCHEMAS)}) or give --out DIR", file=sys.stderr)
        return 2
    sys.stdout.write(schema_text(args.kind))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.schema", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv), parser.prog)


if __name__ == "__main__":
    raise SystemExit(main())

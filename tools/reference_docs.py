"""The reference pages of ``docs/reference/``, generated from the code: ``python -m tools.reference_docs``.

- ``configuration.md``: every key of every configuration file kind, from the JSON Schemas that
  :mod:`tools.schema` derives from the msgspec Structs the robot decodes them with (type,
  default, bounds, description), so the page says what the robot checks.
- ``commands.md``: the ``--help`` of every command line (the console scripts and their
  subcommands, and the ``python -m`` tools), from their argparse parsers, at 100 columns.

``--check`` compares instead of writing and exits 1 naming the pages that differ (a test runs it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path as FilePath
from typing import Any

from tools.schema import SCHEMAS, schema_document

ROOT = FilePath(__file__).resolve().parent.parent
FOLDER = ROOT / "docs" / "reference"
COLUMNS = "100"


def _parsers() -> list[tuple[str, Callable[[], argparse.ArgumentParser]]]:
    """(title, parser factory) of every command line, in the order of the page."""
    from robot_agent import cli
    from tools import calibrate, doctor, fleet, formation_plot, inventory, log_export, sim

    return [
        ("omni-agent", cli.build_parser),
        ("omni-sim", sim.build_parser),
        ("omni-fleet", fleet.build_parser),
        ("omni-doctor", doctor.build_parser),
        ("omni-calibrate", calibrate.build_parser),
        ("omni-inventory", inventory.build_parser),
        ("omni-log", log_export.build_parser),
        ("python -m tools.formation_plot", formation_plot.build_parser),
    ]


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:  # argparse keeps its subcommands here, and nowhere public
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


@contextlib.contextmanager
def _columns() -> Iterator[None]:
    """argparse wraps its help to $COLUMNS: fixed, so that the page does not depend on the terminal."""
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = COLUMNS
    try:
        yield
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved


def commands_page() -> str:
    out = [
        "# Command lines",
        "",
        "Generated from the argparse parsers by `python -m tools.reference_docs`; a test keeps it in",
        "step with the code. What each tool is for: the [guides](../guide/).",
        "",
        "Every command reads its command line the same way (`robot_agent/command_line.py`):",
        "",
        "- each help shows the defaults and ends in examples (a test parses every example);",
        "- a list is a comma list, and the option may also be repeated: `omni-doctor --skip can,camera`",
        "  is `--skip can --skip camera`; a pose is itself a comma list, `X,Y,THETA`, so `--pose`",
        "  repeats;",
        "- one name for one thing: `--robot` is a robot's id, `--camera` a camera device (or frames),",
        "  `--config` a robot or station file, `--plan-loss`/`--plan-latency` what happens to leader",
        "  plans. The earlier names (`omni-agent --id`, `omni-calibrate camera --from`, `omni-sim",
        "  --loss`/`--latency`) still work and say the current one;",
        "- `--version` everywhere; a mistake a user can make (a missing file, interface or device, no",
        "  terminal, a closed pipe, Ctrl-C) ends in one line and an exit code, never a traceback:",
        "  0 done, 1 failed (or not ready), 2 bad arguments or configuration, 130 Ctrl-C, 141 a closed",
        "  pipe.",
        "",
    ]
    with _columns():
        for title, factory in _parsers():
            parser = factory()
            out += [f"## `{title}`", "", "```", parser.format_help().rstrip(), "```", ""]
            for name, sub in _subparsers(parser):
                out += [f"### `{title} {name}`", "", "```", sub.format_help().rstrip(), "```", ""]
    return "\n".join(out).rstrip() + "\n"


def _type(node: dict[str, Any]) -> str:
    if "$ref" in node:
        return "table"
    if "anyOf" in node:
        kinds = [_type(option) for option in node["anyOf"] if option.get("type") != "null"]
        return " or ".join(kinds) + (" (optional)" if any(o.get("type") == "null" for o in node["anyOf"]) else "")
    if "enum" in node:
        return "one of " + ", ".join(f"`{json.dumps(v)}`" for v in node["enum"])
    kind = node.get("type", "any")
    if kind == "array":
        items = node.get("items") or node.get("prefixItems")
        if isinstance(items, list):
            kinds = [_type(item) for item in items]
            if len(set(kinds)) == 1:
                return f"array of {len(kinds)} × {kinds[0]}"
            return "array of " + ", ".join(kinds)
        return f"array of {_type(items)}" if isinstance(items, dict) else "array"
    if kind == "object" and "additionalProperties" in node and isinstance(node["additionalProperties"], dict):
        return f"table of {_type(node['additionalProperties'])}"
    return str(kind)


def _bounds(node: dict[str, Any]) -> str:
    parts = []
    for option in [node, *node.get("anyOf", [])]:
        for key, sign in (("minimum", "≥"), ("exclusiveMinimum", ">"), ("maximum", "≤"), ("exclusiveMaximum", "<")):
            if key in option:
                parts.append(f"{sign} {option[key]:g}")
        for key, words in (("minLength", "length ≥"), ("maxLength", "length ≤")):
            if key in option:
                parts.append(f"{words} {option[key]}")
        least, most = option.get("minItems"), option.get("maxItems")
        if least is not None and least == most:
            parts.append(f"{least} items")
        else:
            parts += [f"items {sign} {n}" for sign, n in (("≥", least), ("≤", most)) if n is not None]
    return ", ".join(parts)


def _description(node: dict[str, Any]) -> str:
    texts = [node.get("description", "")] + [o.get("description", "") for o in node.get("anyOf", [])]
    return _markdown(" ".join(t for t in texts if t))


def _markdown(text: str) -> str:
    """A docstring's text in one table cell: reST's literals as Markdown's, no pipes, no breaks."""
    return text.replace("``", "`").replace("|", "\\|").replace("\n", " ")


def _default(node: dict[str, Any]) -> str:
    if "default" not in node or node["default"] == {}:
        return ""
    return f"`{json.dumps(node['default'], ensure_ascii=False)}`"


def configuration_page() -> str:
    out = [
        "# Configuration files",
        "",
        "Every key of every file kind, generated by `python -m tools.reference_docs` from the JSON",
        "Schemas in [`docs/schema/`](../schema/) (themselves generated from the msgspec Structs the",
        "robot decodes its files with); a test keeps it in step with the code. Unknown keys are",
        "refused. What involves several keys (a formation on its path, δ's bounds, condition (12)) is",
        "checked when the robot loads the files: [configuration](../design/configuration.md).",
        "",
    ]
    for kind, (_, description) in SCHEMAS.items():
        schema = schema_document(kind)
        defs = schema["$defs"]
        root = schema["$ref"].rsplit("/", 1)[1]
        out += [f"## {kind} file", "", description[0].upper() + description[1:] + ".", ""]
        out += _table(defs, root, "", set())
    return "\n".join(out).rstrip() + "\n"


def _table(defs: dict[str, Any], name: str, prefix: str, seen: set[str]) -> list[str]:
    """The rows of one Struct, then one section per table it holds (depth first)."""
    struct = defs[name]
    heading = f"### `[{prefix.rstrip('.')}]`" if prefix else None
    lines = [heading, ""] if heading else []
    if prefix and struct.get("description"):
        lines += [_markdown(struct["description"]), ""]
    lines += ["| key | type | default | bounds | description |", "| --- | --- | --- | --- | --- |"]
    nested = []
    required = set(struct.get("required", ()))
    for field, node in struct.get("properties", {}).items():
        key = prefix + field
        ref = _ref(node)
        if ref is not None and ref not in seen:
            nested.append((key, ref))
        default = "required" if field in required else _default(node)
        lines.append(f"| `{key}` | {_type(node)} | {default} | {_bounds(node)} | {_description(node)} |")
    lines.append("")
    for key, ref in nested:
        lines += _table(defs, ref, key + ".", seen | {name})
    return lines


def _ref(node: dict[str, Any]) -> str | None:
    """The Struct a key holds: itself, or a table of them (e.g. ``[network.members]``)."""
    for candidate in (node, node.get("additionalProperties"), node.get("items"), *node.get("anyOf", [])):
        if isinstance(candidate, dict) and "$ref" in candidate:
            return str(candidate["$ref"].rsplit("/", 1)[1])
    return None


PAGES: dict[str, Callable[[], str]] = {"configuration.md": configuration_page, "commands.md": commands_page}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.reference_docs", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with docs/reference/ instead of writing")
    parser.add_argument("--out", type=FilePath, default=FOLDER, help="the folder (default: docs/reference)")
    args = parser.parse_args(argv)
    stale = []
    for name, page in PAGES.items():
        text = page()
        file = args.out / name
        if args.check:
            if not file.is_file() or file.read_text(encoding="utf-8") != text:
                stale.append(str(file))
        else:
            args.out.mkdir(parents=True, exist_ok=True)
            file.write_text(text, encoding="utf-8")
            print(f"wrote {file}")
    if stale:
        print(f"out of date (python -m tools.reference_docs): {', '.join(stale)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

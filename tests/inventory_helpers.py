"""The deployment's own files, as the fleet inventory makes them (``deploy/inventory.toml``
through :mod:`tools.inventory`), for the tests that run with the files a lab installs."""

from __future__ import annotations

from pathlib import Path

from tools.inventory import Inventory, fleet_files, read_inventory, write_files

ROOT = Path(__file__).resolve().parent.parent
DEPLOY = ROOT / "deploy"
INVENTORY = DEPLOY / "inventory.toml"


def shipped_inventory() -> Inventory:
    return read_inventory(INVENTORY)


def made_files(folder: Path, inventory: Path = INVENTORY) -> Path:
    """Every file the inventory makes (``NAME.toml`` per robot and station, ``fleet.toml``,
    ``zenoh-router.json5``), written into ``folder``; ``folder``."""
    write_files(fleet_files(read_inventory(inventory)), folder)
    return folder


def inventory_text(robots: list[tuple[str, str]], stations: list[tuple[str, str, int]], **top: str) -> str:
    """An inventory of ``robots`` (name, address; their ids in order, from 0) and ``stations``
    (name, address, operator id); ``top`` adds top-level keys (TOML values as text)."""
    lines = [f"{key} = {value}" for key, value in {"fleet": '"fleet.toml"', "templates": '"templates"', **top}.items()]
    for index, (name, address) in enumerate(robots):
        lines += ["", "[[robot]]", f'name = "{name}"', f"id = {index}", f'address = "{address}"']
        lines.append("node_ids = [1, 2, 3]")
    for name, address, operator in stations:
        lines += ["", "[[station]]", f'name = "{name}"', f'address = "{address}"', f"operator_id = {operator}"]
    return "\n".join(lines) + "\n"

"""The fleet inventory (``deploy/inventory.toml``) and the files made from it: ``omni-inventory``.

One file lists every robot (name, id, LAN address, CAN interface, drive node ids) and every
station (name, address, operator sender id) of a lab's fleet. Everything that depends on who is
in the fleet is made from it, so that a fourth robot or another subnet is one more entry:

* each robot's **robot file**: the inventory's robot template (``templates/robot.toml``) with
  its id, name, drives and Zenoh endpoints (the peer mesh: it listens on its address and
  connects to every other robot; behind a router: a client of the first station);
* each station's **station file** (``templates/station.toml``): it connects to every robot (or to
  the router);
* the **fleet file**: the lab's own fleet file (path, formation, safety) with ``[network]
  operators`` (the stations' sender ids, in their order) and ``[network.members]`` (the names,
  robot 0 first) added; the lab's file must not set them itself;
* the base station's **Zenoh router** file (``templates/zenoh-router.json5``) with its access
  control (:func:`comms.access_control.fleet_access_control`);
* the certificates' ``NAME=ADDRESS`` list for ``deploy/fleet-certificates.sh --inventory``.

Pure text in, text out, and only the standard library beside :mod:`comms.access_control`:
``deploy/install.sh`` runs this module with the system's Python before the package is installed.
Whether a robot's id is a slot of the fleet's formation is checked where the formation is known
(``omni-inventory check``, and every agent at its start).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import re
import string
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from comms.access_control import COMMON_NAME, fleet_access_control
from robot_agent.command_line import add_command, new_parser
from robot_agent.entry_point import guarded
from robot_agent.version import add_version_option

_RESERVED_NAMES = {"fleet", "zenoh-router", "robot", "station", "fleet-ca"}  # the files' own names
_CAN = re.compile(r"^[a-z0-9_]+:[A-Za-z0-9_.-]+$")  # interface:channel, as robot files take it
NETWORKS = ("mesh", "router")
TEMPLATES = ("robot.toml", "station.toml", "zenoh-router.json5")
_TEMPLATE_START = "$header"  # a template's lines before it describe the template and are dropped


class InventoryError(ValueError):
    """A bad inventory, in one line naming the file and the entry."""


@dataclass(frozen=True)
class RobotEntry:
    """One ``[[robot]]``: its host and certificate name, its one id (0 leads, 1.. the formation's
    slots), its LAN address, the CAN interface of its drives (``socketcan:can0``), the drives'
    node ids (wheel 1, 2, ...) and optionally their serial numbers (0x1018:4)."""

    name: str
    id: int
    address: str
    can: str
    node_ids: tuple[int, ...]
    serial_numbers: tuple[int, ...] | None = None

    @property
    def role(self) -> str:
        return "leader" if self.id == 0 else "follower"


@dataclass(frozen=True)
class StationEntry:
    """One ``[[station]]``: an operator's computer, its address and its sender id for stop and
    resume (``[network] operators``)."""

    name: str
    address: str
    operator_id: int


@dataclass(frozen=True)
class Inventory:
    """A read and checked inventory; ``robots`` in id order (robot 0 first)."""

    file: Path
    fleet_file: Path
    templates: Path
    port: int
    network: str
    robots: tuple[RobotEntry, ...]
    stations: tuple[StationEntry, ...]

    def robot(self, name: str) -> RobotEntry:
        for robot in self.robots:
            if robot.name == name:
                return robot
        known = ", ".join(robot.name for robot in self.robots)
        raise InventoryError(f"{self.file}: no robot {name!r} (the robots: {known})")

    def station(self, name: str) -> StationEntry:
        for station in self.stations:
            if station.name == name:
                return station
        known = ", ".join(station.name for station in self.stations) or "none"
        raise InventoryError(f"{self.file}: no station {name!r} (the stations: {known})")

    def endpoint(self, address: str) -> str:
        return f"tls/{address}:{self.port}"

    @property
    def router(self) -> StationEntry | None:
        """The station whose Zenoh router everyone connects to (``network = "router"``)."""
        return self.stations[0] if self.network == "router" and self.stations else None


# -- reading ------------------------------------------------------------------------------------
def read_inventory(file: str | Path) -> Inventory:
    """Read and check an inventory; every problem is an :class:`InventoryError` in one line."""
    file = Path(file)
    try:
        data = tomllib.loads(file.read_text())
    except FileNotFoundError:
        raise InventoryError(f"{file}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InventoryError(f"{file}: cannot read it: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InventoryError(f"{file}: not valid TOML: {exc}") from None
    at = _Where(file)
    known = {"fleet", "templates", "port", "network", "robot", "station"}
    at.no_unknown(data, known, "")
    fleet_file = file.parent / at.text(data, "fleet", "")
    templates = file.parent / at.text(data, "templates", "", default="templates")
    port = at.integer(data, "port", "", default=7447, low=1, high=65535)
    network = at.text(data, "network", "", default="mesh")
    if network not in NETWORKS:
        raise at.error("network", f"expected one of {', '.join(NETWORKS)}, got {network!r}")
    robot_tables = at.tables(data, "robot")
    if not robot_tables:
        raise at.error("robot", "no robots: add a [[robot]] table for each (robot 0, the leader, first)")
    robots = tuple(sorted((_robot(at, table, index) for index, table in enumerate(robot_tables)), key=_by_id))
    stations = tuple(_station(at, table, index) for index, table in enumerate(at.tables(data, "station")))
    _check_fleet(at, robots, stations, network)
    return Inventory(file, fleet_file, templates, port, network, robots, stations)


def _by_id(robot: RobotEntry) -> int:
    return robot.id


def _robot(at: _Where, table: dict, index: int) -> RobotEntry:
    where = f"robot[{index}]."
    at.no_unknown(table, {"name", "id", "address", "can", "node_ids", "serial_numbers"}, where)
    name, robot_id, address = at.name(table, where), at.integer(table, "id", where, 0, 65535), at.address(table, where)
    node_ids = at.integers(table, "node_ids", where, low=1, high=127)
    if len(set(node_ids)) != len(node_ids):
        raise at.error(where + "node_ids", f"each drive's node id once, got {list(node_ids)}")
    serials = at.integers(table, "serial_numbers", where, low=0, high=2**32 - 1, optional=True)
    if serials is not None and len(serials) != len(node_ids):
        raise at.error(where + "serial_numbers", f"one per drive of node_ids ({len(node_ids)}), got {len(serials)}")
    can = at.text(table, "can", where, default="socketcan:can0")
    if not _CAN.fullmatch(can):
        raise at.error(where + "can", f"expected interface:channel such as socketcan:can0, got {can!r}")
    return RobotEntry(
        name=name,
        id=robot_id,
        address=address,
        can=can,
        node_ids=node_ids,
        serial_numbers=serials,
    )


def _station(at: _Where, table: dict, index: int) -> StationEntry:
    where = f"station[{index}]."
    at.no_unknown(table, {"name", "address", "operator_id"}, where)
    return StationEntry(
        name=at.name(table, where),
        address=at.address(table, where),
        operator_id=at.integer(table, "operator_id", where, low=0, high=65535),
    )


def _check_fleet(at: _Where, robots: tuple[RobotEntry, ...], stations: tuple[StationEntry, ...], network: str) -> None:
    """What no single entry shows: ids 0..N-1 each once, every name and address once, and no
    station's sender id that is also a robot's."""
    ids = [robot.id for robot in robots]
    if ids != list(range(len(robots))):
        raise at.error("robot", f"the robots' ids are 0 (the leader), 1, ... {len(robots) - 1}, each once; got {ids}")
    everyone: list[RobotEntry | StationEntry] = [*robots, *stations]
    names = [member.name for member in everyone]
    for name in names:
        if names.count(name) > 1:
            raise at.error("robot", f"the name {name!r} is given twice (each robot and station has its own)")
    addresses = [member.address for member in everyone]
    for address in addresses:
        if addresses.count(address) > 1:
            owners = [member.name for member in everyone if member.address == address]
            raise at.error("robot", f"{' and '.join(owners)} have the same address {address}")
    operators = [station.operator_id for station in stations]
    for station in stations:
        if operators.count(station.operator_id) > 1:
            raise at.error(
                "station", f"the operator_id {station.operator_id} is given twice (each station has its own)"
            )
        if station.operator_id in ids:
            raise at.error(
                "station",
                f"{station.name}: operator_id {station.operator_id} is robot {station.operator_id}'s id: its "
                "commands and that robot's messages would not be told apart (take an id above the robots', 200)",
            )
    if network == "router" and not stations:
        raise at.error("network", 'network = "router" needs a [[station]] (the first runs the router)')


class _Where:
    """Errors that name the file and the key (``FILE: robot[1].address: ...``) and typed reads."""

    def __init__(self, file: Path) -> None:
        self.file = file

    def error(self, key: str, message: str) -> InventoryError:
        return InventoryError(f"{self.file}: {key}: {message}")

    def no_unknown(self, table: dict, known: set[str], where: str) -> None:
        for key in table:
            if key not in known:
                raise self.error(where + key, f"unknown key (known: {', '.join(sorted(known))})")

    def tables(self, data: dict, key: str) -> list[dict]:
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(entry, dict) for entry in value):
            raise self.error(key, f"expected [[{key}]] tables")
        return value

    def text(self, table: dict, key: str, where: str, default: str | None = None) -> str:
        value = table.get(key, default)
        if value is None:
            raise self.error(where + key, "missing")
        if not isinstance(value, str) or not value:
            raise self.error(where + key, f"expected a string, got {value!r}")
        return value

    def integer(self, table: dict, key: str, where: str, low: int, high: int, default: int | None = None) -> int:
        value = table.get(key, default)
        if value is None:
            raise self.error(where + key, "missing")
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise self.error(where + key, f"expected an integer from {low} to {high}, got {value!r}")
        return value

    def integers(self, table: dict, key: str, where: str, low: int, high: int, optional: bool = False):
        value = table.get(key)
        if value is None:
            if optional:
                return None
            raise self.error(where + key, "missing")
        if (
            not isinstance(value, list)
            or not value
            or not all(isinstance(item, int) and not isinstance(item, bool) and low <= item <= high for item in value)
        ):
            raise self.error(where + key, f"expected an array of integers from {low} to {high}, got {value!r}")
        return tuple(value)

    def name(self, table: dict, where: str) -> str:
        name = self.text(table, "name", where)
        if not COMMON_NAME.fullmatch(name) or name in _RESERVED_NAMES:
            raise self.error(
                where + "name",
                f"expected a host name (letters, digits, '.', '-', '_'; not {', '.join(sorted(_RESERVED_NAMES))}), "
                f"got {name!r}",
            )
        return name

    def address(self, table: dict, where: str) -> str:
        text = self.text(table, "address", where)
        try:
            address = ipaddress.ip_address(text)
        except ValueError:
            raise self.error(where + "address", f"expected an IP address such as 192.168.50.11, got {text!r}") from None
        if address.is_multicast or address.is_unspecified:
            raise self.error(where + "address", f"{text} is not one host's address")
        return str(address)


# -- the files ----------------------------------------------------------------------------------
def _template(inventory: Inventory, name: str) -> string.Template:
    file = inventory.templates / name
    try:
        text = file.read_text()
    except OSError:
        raise InventoryError(f"{inventory.file}: templates: {file}: file not found") from None
    if _TEMPLATE_START in text:
        text = text[text.index(_TEMPLATE_START) :]
    return string.Template(text)


def _fill(inventory: Inventory, template: str, **values: str) -> str:
    try:
        return _template(inventory, template).substitute(values)
    except (KeyError, ValueError) as exc:
        placeholders = ", ".join(f"${key}" for key in sorted(values))
        raise InventoryError(
            f"{inventory.templates / template}: placeholder {exc} is not one of {placeholders} (write $$ for a $)"
        ) from None


def _toml_list(items) -> str:
    return json.dumps(list(items))


def _made_from(inventory: Inventory, comment: str, *lines: str) -> str:
    made = (
        f"{comment} Made by omni-inventory from {inventory.file.name}; edit the inventory, not this, for who is where."
    )
    return "\n".join((*(f"{comment} {line}" for line in lines), made))


def robot_file_text(inventory: Inventory, name: str) -> str:
    """The robot file of robot ``name``: the robot template filled in."""
    robot = inventory.robot(name)
    role = "the leader" if robot.id == 0 else f"the follower in formation slot {robot.id}"
    header = _made_from(
        inventory,
        "#",
        f"Robot {robot.name} of the fleet: robot {robot.id}, {role} (its role follows from its id).",
        f"Install as /etc/omniformation/robot.toml on that robot (deploy/install.sh --robot {robot.name}).",
        "Paths are relative to this file. Check it with:",
        "  /opt/omniformation/bin/omni-agent --config /etc/omniformation/robot.toml --check",
    )
    if robot.serial_numbers is None:
        serials = "# serial_numbers = [0, 0, 0]    # 0x1018:4 of each drive: a swapped cable is then refused at start"
    else:
        serials = f"serial_numbers = {_toml_list(robot.serial_numbers)}   # 0x1018:4: a swapped cable is refused"
    return _fill(
        inventory,
        "robot.toml",
        header=header,
        id=str(robot.id),
        name=robot.name,
        can=robot.can,
        node_ids=_toml_list(robot.node_ids),
        serial_numbers=serials,
        comms=_comms(inventory, robot.name, listen=robot.address, mutual=True),
    )


def station_file_text(inventory: Inventory, name: str) -> str:
    """The station file of station ``name``: the station template filled in."""
    station = inventory.station(name)
    header = _made_from(
        inventory,
        "#",
        f"Station {station.name} of the fleet (operator sender id {station.operator_id}).",
        f"Install as /etc/omniformation/station.toml (deploy/install.sh --station {station.name}).",
    )
    return _fill(inventory, "station.toml", header=header, comms=_comms(inventory, station.name, listen=None))


def _comms(inventory: Inventory, name: str, listen: str | None, mutual: bool = False) -> str:
    """``[comms]`` and ``[comms.tls]`` of member ``name``: in the mesh a robot listens on its
    address and connects to every other robot, a station connects to every robot; behind the
    router everyone is the router's client."""
    router = inventory.router
    if router is not None:
        lines = [
            "# Zenoh on the robot LAN, TLS with certificates from deploy/fleet-certificates.sh, through the",
            f"# Zenoh router on {router.name} (zenoh-router.json5): a client of it.",
            "[comms]",
            'mode = "client"',
            f"connect = {_toml_list([inventory.endpoint(router.address)])}",
        ]
    else:
        others = [inventory.endpoint(robot.address) for robot in inventory.robots if robot.name != name]
        lines = [
            "# Zenoh on the robot LAN, TLS with certificates from deploy/fleet-certificates.sh. A peer mesh:",
            "# each robot listens on its own address and connects to the others (a robot that is not up yet",
            "# is retried in the background).",
            "[comms]",
            'mode = "peer"',
            *([f"listen = {_toml_list([inventory.endpoint(listen)])}"] if listen else []),
            f"connect = {_toml_list(others)}",
        ]
    lines += [
        "multicast_scouting = false      # members find each other by address, not by multicast",
        "",
        "[comms.tls]                     # mutual TLS: both ends show a certificate signed by the fleet CA",
        'ca = "tls/fleet-ca.pem"',
        f'certificate = "tls/{name}.pem"',
        f'key = "tls/{name}.key"',
    ]
    if mutual:
        lines.append("mutual = true")
    return "\n".join(lines)


def fleet_file_text(inventory: Inventory) -> str:
    """The lab's fleet file with ``[network] operators`` and ``[network.members]`` added."""
    file = inventory.fleet_file
    try:
        text = file.read_text()
        table = tomllib.loads(text)
    except OSError:
        raise InventoryError(f"{inventory.file}: fleet: {file}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise InventoryError(f"{file}: not valid TOML: {exc}") from None
    network = table.get("network", {})
    for key in ("operators", "members"):
        if key in network:
            raise InventoryError(
                f"{file}: network.{key}: made from the inventory {inventory.file.name}; remove it from the fleet file"
            )
    operators = f"operators = {_toml_list(station.operator_id for station in inventory.stations)}"
    operators = f"{operators:<31} # the stations' sender ids, in their order (from the inventory)"
    header = re.compile(r"^\[network\][ \t]*(#.*)?$", re.MULTILINE)
    found = header.search(text)
    if found:
        text = text[: found.end()] + "\n" + operators + text[found.end() :]
    else:
        text = text.rstrip("\n") + "\n\n[network]\n" + operators
    members = [
        "",
        "[network.members]               # the certificates' common names, from the inventory",
        f"{'robots = ' + _toml_list(robot.name for robot in inventory.robots):<31} # robot 0 (the leader), 1, ...",
        f"stations = {_toml_list(station.name for station in inventory.stations)}",
    ]
    return text.rstrip("\n") + "\n" + "\n".join(members) + "\n"


def router_file_text(inventory: Inventory, station: str | None = None) -> str:
    """The Zenoh router file of ``station`` (the first station when None), with the fleet's
    access control."""
    if not inventory.stations:
        raise InventoryError(f"{inventory.file}: station: no [[station]] to run a router")
    host = inventory.station(station) if station else inventory.stations[0]
    fleet_name = tomllib.loads(inventory.fleet_file.read_text()).get("name", "")
    control = fleet_access_control(
        fleet_name, [robot.name for robot in inventory.robots], [station.name for station in inventory.stations]
    )
    header = _made_from(inventory, "//", f"The Zenoh router on station {host.name}.")
    return _fill(
        inventory,
        "zenoh-router.json5",
        header=header,
        listen=inventory.endpoint(host.address),
        certificate=host.name,
        access_control=json.dumps(control, indent=2).replace("\n", "\n  "),
    )


def members(inventory: Inventory) -> list[str]:
    """``NAME=ADDRESS`` of every member, for ``deploy/fleet-certificates.sh``."""
    robots = [f"{robot.name}={robot.address}" for robot in inventory.robots]
    return robots + [f"{station.name}={station.address}" for station in inventory.stations]


def robot_files(inventory: Inventory, name: str) -> dict[str, str]:
    """What one robot needs in /etc/omniformation: its robot file and the fleet file."""
    return {"robot.toml": robot_file_text(inventory, name), "fleet.toml": fleet_file_text(inventory)}


def station_files(inventory: Inventory, name: str) -> dict[str, str]:
    """What one station needs in /etc/omniformation: its station file, the fleet file and its
    router's file."""
    return {
        "station.toml": station_file_text(inventory, name),
        "fleet.toml": fleet_file_text(inventory),
        "zenoh-router.json5": router_file_text(inventory, name),
    }


def fleet_files(inventory: Inventory) -> dict[str, str]:
    """Every file of the fleet side by side: ``NAME.toml`` per robot and station, the fleet file
    and the first station's router (all their paths, ``fleet.toml`` and ``tls/``, line up)."""
    files = {f"{robot.name}.toml": robot_file_text(inventory, robot.name) for robot in inventory.robots}
    files |= {f"{station.name}.toml": station_file_text(inventory, station.name) for station in inventory.stations}
    files["fleet.toml"] = fleet_file_text(inventory)
    if inventory.stations:
        files["zenoh-router.json5"] = router_file_text(inventory)
    return files


def write_files(files: dict[str, str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in files.items():
        (out / name).write_text(text)
        written.append(out / name)
    return written


def check_against_fleet(inventory: Inventory, out: Path) -> str:
    """Load every made robot and station file the way the agent and omni-fleet do (the fleet
    file's formation must have exactly the inventory's robots as its slots); a summary line per
    robot. Needs the package installed (not only the standard library)."""
    try:
        from robot_agent.config.robot import load_fleet_config
        from robot_agent.config.toml_reader import ConfigError
    except ImportError as exc:  # the standard library's Python of a fresh checkout
        raise InventoryError(
            f"check loads the fleet with the package, which this Python lacks ({exc.name}): run the installed "
            "omni-inventory (deploy/install.sh --station NAME) or pip install . first; write needs no package"
        ) from None
    files = fleet_files(inventory)
    write_files({"fleet.toml": files["fleet.toml"]}, out)
    try:
        fleet = load_fleet_config(out / "fleet.toml")
    except ConfigError as exc:
        raise InventoryError(str(exc).replace(str(out / "fleet.toml"), str(inventory.fleet_file))) from None
    slots = [0, *fleet.formation.followers]
    ids = [robot.id for robot in inventory.robots]
    if sorted(slots) != ids:
        raise InventoryError(
            f"{inventory.file}: robot: the robots' ids {ids} are not the formation {fleet.formation.name!r}'s "
            f"robots {sorted(slots)} (the leader 0 and each follower slot): add or remove robots, or change "
            f"[formation] in {inventory.fleet_file.name}"
        )
    lines = []
    for robot in inventory.robots:
        role = "leader" if robot.id == 0 else f"follower in slot {robot.id}"
        drives = ", ".join(str(node) for node in robot.node_ids)
        lines.append(f"robot {robot.id}  {robot.name:<12} {robot.address:<15} {role}, drives {drives} on {robot.can}")
    for station in inventory.stations:
        lines.append(f"station  {station.name:<12} {station.address:<15} operator id {station.operator_id}")
    where = (
        "every robot a peer of the others" if inventory.router is None else f"through {inventory.router.name}'s router"
    )
    lines.append(f"fleet {fleet.name!r}: {len(inventory.robots)} robots, formation {fleet.formation.name!r}, {where}")
    return "\n".join(lines)


# -- the command line ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = new_parser(
        "omni-inventory",
        "The fleet's files made from its one inventory: robot files, station files, the fleet "
        "file's members, the router's access control, the certificates' names.",
        "omni-inventory --inventory deploy/inventory.toml check",
        "omni-inventory --inventory deploy/inventory.toml write --out /tmp/fleet-files",
        "omni-inventory --inventory deploy/inventory.toml robot omni-2 --out /tmp/omni-2",
        "deploy/fleet-certificates.sh --inventory deploy/inventory.toml fleet-tls",
    )
    parser.add_argument("--inventory", type=Path, default=Path("deploy/inventory.toml"), help="the inventory")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_command(
        commands,
        "check",
        "check the inventory and its fleet file; one line per member",
        "omni-inventory --inventory deploy/inventory.toml check",
    )
    write = add_command(
        commands,
        "write",
        "every robot's and station's file, the fleet file, the router's",
        "omni-inventory write --out /tmp/fleet-files",
    )
    write.add_argument("--out", type=Path, required=True, help="the folder to write them into (required)")
    robot = add_command(
        commands, "robot", "one robot's robot.toml and fleet.toml", "omni-inventory robot omni-2 --out /tmp/omni-2"
    )
    robot.add_argument("name", help="the robot's name in the inventory")
    robot.add_argument("--out", type=Path, required=True, help="the folder to write them into (required)")
    station = add_command(
        commands,
        "station",
        "one station's station.toml, fleet.toml, zenoh-router.json5",
        "omni-inventory station base --out /tmp/base",
    )
    station.add_argument("name", help="the station's name in the inventory")
    station.add_argument("--out", type=Path, required=True, help="the folder to write them into (required)")
    names = add_command(
        commands, "names", "the robots' (or stations') names, one per line", "omni-inventory names --stations"
    )
    names.add_argument("--stations", action="store_true", help="the stations' names instead (default: the robots')")
    add_command(
        commands,
        "members",
        "NAME=ADDRESS of every member (for fleet-certificates.sh)",
        "omni-inventory --inventory deploy/inventory.toml members",
    )
    add_version_option(parser)
    return parser


@guarded("omni-inventory")
def main(argv: list[str] | None = None) -> int:
    from robot_agent.completion import parse_command_line

    args = parse_command_line(build_parser(), argv)
    if isinstance(args, int):
        return args
    try:
        inventory = read_inventory(args.inventory)
        if args.command == "check":
            import tempfile

            with tempfile.TemporaryDirectory(prefix="omni-inventory-") as scratch:
                print(check_against_fleet(inventory, Path(scratch)))
        elif args.command == "names":
            print("\n".join(member.name for member in (inventory.stations if args.stations else inventory.robots)))
        elif args.command == "members":
            print("\n".join(members(inventory)))
        else:
            if args.command == "write":
                files = fleet_files(inventory)
            elif args.command == "robot":
                files = robot_files(inventory, args.name)
            else:
                files = station_files(inventory, args.name)
            for path in write_files(files, args.out):
                print(f"omni-inventory: wrote {path}")
    except InventoryError as exc:
        print(f"omni-inventory: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        raise  # its reader has gone (robot_agent.entry_point)
    except OSError as exc:
        print(f"omni-inventory: {exc.filename or ''}: {exc.strerror}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

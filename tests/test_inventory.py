"""The fleet inventory (tools/inventory.py, ``omni-inventory``): one file lists the robots and the
stations, and every robot file, station file, the fleet file's members, the router's access
control and the certificates' names are made from it. Pure text checks, the command line, and
every made file loaded by the loaders the agent and omni-fleet use."""

from __future__ import annotations

import json
import re
import shutil
import tomllib

import pytest
from inventory_helpers import DEPLOY, INVENTORY, inventory_text, made_files

from comms.access_control import fleet_access_control
from robot_agent.config.robot import load_fleet_config
from tools import inventory as inv

# Documentation addresses (RFC 5737): written into files, never contacted.
FOUR = [("omni-1", "192.0.2.11"), ("omni-2", "192.0.2.12"), ("omni-3", "192.0.2.13"), ("omni-4", "192.0.2.14")]
BASE = [("base", "192.0.2.1", 200)]


def lab(tmp_path, robots=FOUR, stations=BASE, formation="four", **top):
    """An inventory of the lab's own in ``tmp_path``, with the shipped templates and a fleet file
    that flies ``formation``."""
    shutil.copytree(DEPLOY / "templates", tmp_path / "templates")
    fleet = (DEPLOY / "fleet.toml").read_text().replace('builtin = "paper"', f'builtin = "{formation}"')
    (tmp_path / "fleet.toml").write_text(fleet)
    (tmp_path / "inventory.toml").write_text(inventory_text(robots, stations, **top))
    return tmp_path / "inventory.toml"


def test_the_shipped_inventory_is_the_papers_three_robots_and_a_station():
    shipped = inv.read_inventory(INVENTORY)
    assert [(robot.name, robot.id, robot.role) for robot in shipped.robots] == [
        ("omni-1", 0, "leader"),
        ("omni-2", 1, "follower"),
        ("omni-3", 2, "follower"),
    ]
    assert inv.members(shipped) == [
        "omni-1=192.168.50.11",
        "omni-2=192.168.50.12",
        "omni-3=192.168.50.13",
        "base=192.168.50.1",
    ]


def test_each_made_file_has_its_members_endpoints_and_the_fleet_its_members(tmp_path):
    folder = made_files(tmp_path / "made", lab(tmp_path))
    addresses = dict(FOUR)
    for name, address in FOUR:
        table = tomllib.loads((folder / f"{name}.toml").read_text())
        assert table["robot"]["name"] == name and table["robot"]["id"] == FOUR.index((name, address))
        assert table["comms"]["listen"] == [f"tls/{address}:7447"]
        assert table["comms"]["connect"] == [f"tls/{other}:7447" for who, other in addresses.items() if who != name]
        assert table["comms"]["tls"]["certificate"] == f"tls/{name}.pem"
    station = tomllib.loads((folder / "base.toml").read_text())
    assert station["comms"]["connect"] == [f"tls/{address}:7447" for address in addresses.values()]
    assert "listen" not in station["comms"]
    fleet = load_fleet_config(folder / "fleet.toml")
    assert fleet.network.robot_names == tuple(addresses) and fleet.network.station_names == ("base",)
    assert fleet.network.operators == (200,) and fleet.formation.followers == [1, 2, 3]
    # The router's access control is the fleet's, for exactly these members.
    router = (folder / "zenoh-router.json5").read_text()
    start = router.index("access_control: ") + len("access_control: ")
    table = json.JSONDecoder().raw_decode(router[start:])[0]
    assert table == fleet_access_control("lab", [name for name, _ in FOUR], ["base"])
    assert '"tls/192.0.2.1:7447"' in router and "/etc/omniformation/tls/base.pem" in router


def test_behind_a_router_every_member_is_its_client(tmp_path):
    folder = made_files(tmp_path / "made", lab(tmp_path, network='"router"'))
    for name in ("omni-1", "omni-4", "base"):
        comms = tomllib.loads((folder / f"{name}.toml").read_text())["comms"]
        assert comms["mode"] == "client" and comms["connect"] == ["tls/192.0.2.1:7447"], name
        assert "listen" not in comms


def test_check_loads_the_fleet_and_names_each_member(tmp_path, capsys):
    assert inv.main(["--inventory", str(lab(tmp_path)), "check"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("robot 0  omni-1") and "leader, drives 1, 2, 3 on socketcan:can0" in lines[0]
    assert lines[3].startswith("robot 3  omni-4") and "follower in slot 3" in lines[3]
    assert lines[-1] == "fleet 'lab': 4 robots, formation 'four', every robot a peer of the others"


def test_robots_that_are_not_the_formations_are_refused_at_the_check(tmp_path, capsys):
    assert inv.main(["--inventory", str(lab(tmp_path, formation="paper")), "check"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(
        "robot: the robots' ids [0, 1, 2, 3] are not the formation 'paper''s robots [0, 1, 2] (the leader 0 and "
        "each follower slot): add or remove robots, or change [formation] in fleet.toml"
    ), err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda text: text.replace("id = 3", "id = 5"), "robot: the robots' ids are 0 (the leader), 1, ... 3"),
        (lambda text: text.replace("id = 0", "id = 1", 1), "each once; got [1, 1, 2, 3]"),
        (lambda text: text.replace('"omni-4"', '"omni-3"'), "the name 'omni-3' is given twice"),
        (lambda text: text.replace("192.0.2.14", "192.0.2.13"), "omni-3 and omni-4 have the same address 192.0.2.13"),
        (lambda text: text.replace("192.0.2.14", "10.0.7"), "robot[3].address: expected an IP address"),
        (lambda text: text.replace("192.0.2.14", "224.0.0.1"), "robot[3].address: 224.0.0.1 is not one host's"),
        (lambda text: text.replace("operator_id = 200", "operator_id = 2"), "base: operator_id 2 is robot 2's id"),
        (lambda text: text.replace('"omni-2"', '"fleet"'), "robot[1].name: expected a host name"),
        (lambda text: text.replace("node_ids = [1, 2, 3]", "node_ids = [1, 1, 3]", 1), "each drive's node id once"),
        (lambda text: text.replace("node_ids = [1, 2, 3]", "node_ids = [1, 2, 300]", 1), "from 1 to 127"),
        (lambda text: text + "\n[[robot]]\nname = 'omni-5'\n", "robot[4].id: missing"),
        (lambda text: text.replace("templates =", "templtes ="), "templtes: unknown key"),
        (lambda text: text.replace('fleet = "fleet.toml"', 'fleet = "fleet.toml"\nnetwork = "star"'), "network:"),
        (lambda text: text.replace("[[station]]", "[nope]"), "nope: unknown key"),
        (lambda text: text + "\nport = 0", "station[0].port: unknown key"),  # TOML: after [[station]], its key
        (lambda text: text + "\nport = 1\nport = 2", "not valid TOML"),
        (lambda text: "port = 0\n" + text, "port: expected an integer from 1 to 65535, got 0"),
    ],
)
def test_a_bad_inventory_is_refused_in_one_line_naming_the_entry(tmp_path, capsys, change, says):
    file = lab(tmp_path)
    file.write_text(change(file.read_text()))
    assert inv.main(["--inventory", str(file), "write", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1 and err.startswith(f"omni-inventory: {file}"), err
    assert not (tmp_path / "out").exists()


def test_a_fleet_file_that_names_its_members_itself_is_refused(tmp_path, capsys):
    file = lab(tmp_path)
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(fleet.read_text().replace("\n[network] ", "\n[network]\noperators = [201] #"))
    assert inv.main(["--inventory", str(file), "write", "--out", str(tmp_path / "out")]) == 2
    assert "network.operators: made from the inventory inventory.toml; remove it" in capsys.readouterr().err


def test_a_template_with_an_unknown_placeholder_is_refused(tmp_path, capsys):
    file = lab(tmp_path)
    template = tmp_path / "templates" / "robot.toml"
    template.write_text(template.read_text() + "\n# $wheel_count\n")
    assert inv.main(["--inventory", str(file), "robot", "omni-1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "placeholder 'wheel_count' is not one of $can, $comms, $header, $id, $name" in err


def test_one_robots_files_and_the_names_for_the_scripts(tmp_path, capsys):
    file = lab(tmp_path)
    assert inv.main(["--inventory", str(file), "robot", "omni-4", "--out", str(tmp_path / "out")]) == 0
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == ["fleet.toml", "robot.toml"]
    assert 'name = "omni-4"' in (tmp_path / "out" / "robot.toml").read_text()
    assert inv.main(["--inventory", str(file), "names"]) == 0
    assert inv.main(["--inventory", str(file), "names", "--stations"]) == 0
    assert inv.main(["--inventory", str(file), "robot", "omni-9", "--out", str(tmp_path / "nine")]) == 2
    out, err = capsys.readouterr()
    assert out.splitlines()[-5:] == ["omni-1", "omni-2", "omni-3", "omni-4", "base"]
    assert err.strip().endswith("no robot 'omni-9' (the robots: omni-1, omni-2, omni-3, omni-4)")


def test_no_robot_count_or_address_is_written_in_deploy_but_in_the_inventory():
    """The inventory is the one place: the templates, the fleet file, the scripts and the units
    name no robot and no address (the README's examples aside)."""
    files = [*sorted((DEPLOY / "templates").iterdir()), DEPLOY / "fleet.toml", *sorted((DEPLOY / "systemd").iterdir())]
    files += [DEPLOY / "install.sh", DEPLOY / "fleet-certificates.sh"]
    for file in files:
        text = file.read_text()
        assert not re.search(r"\b\d{1,3}\.\d{1,3}\.\d{1,3}\.\d{1,3}\b", text), file
        assert not re.search(r"\bomni-\d\b|\bfollower[12]\b", text), file


def test_check_without_the_package_says_so_in_one_line(tmp_path):
    """install.sh and fleet-certificates.sh run the module with the system's Python, which may
    lack the package's dependencies: ``write`` works there, ``check`` says what it needs."""
    import subprocess
    import sys

    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "msgspec.py").write_text("raise ImportError('not installed here', name='msgspec')\n")
    environment = {"PYTHONPATH": f"{blocked}:{DEPLOY.parent}", "PATH": "/usr/bin:/bin"}
    command = [sys.executable, "-I", "-c", "import sys; sys.path[:0] = sys.argv[1].split(':');"
               "from tools.inventory import main; sys.exit(main(sys.argv[2:]))", environment["PYTHONPATH"]]  # fmt: skip
    wrote = subprocess.run([*command, "--inventory", str(INVENTORY), "write", "--out", str(tmp_path / "out")],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    assert wrote.returncode == 0, wrote.stderr
    checked = subprocess.run(
        [*command, "--inventory", str(INVENTORY), "check"], capture_output=True, text=True, timeout=60
    )
    assert checked.returncode == 2 and len(checked.stderr.strip().splitlines()) == 1, checked.stderr
    assert "check loads the fleet with the package, which this Python lacks (msgspec)" in checked.stderr

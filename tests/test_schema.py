"""Configuration by schema: the JSON Schema an editor checks a file with is the one the robot
decodes it with, every shipped file passes it, and a typo is refused by both."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from localization.camera import CameraModel
from localization.lines import ColorClasses
from robot_agent.config.camera_file import camera_file_text
from robot_agent.config.robot import load_fleet_config
from robot_agent.config.toml_reader import ConfigError
from tools import schema

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = {
    "robot": ["examples/robot.toml"],
    "fleet": ["examples/fleet.toml", "deploy/fleet.toml"],
    "path": ["robot_agent/data/paths/lemniscate.toml"],
    "formation": [
        "robot_agent/data/formations/paper.toml",
        "robot_agent/data/formations/four.toml",
        "robot_agent/data/formations/six.toml",
        "robot_agent/data/formations/ten.toml",
        "robot_agent/data/formations/twenty.toml",
        "tests/data/own_track/abreast.toml",
    ],
    "scenario": [
        "tools/data/scenarios/paper.toml",
        "tools/data/scenarios/six.toml",
        "tools/data/scenarios/ten.toml",
        "tools/data/scenarios/twenty.toml",
        "tests/data/own_track/mine.toml",
    ],
}


def validator(kind: str) -> jsonschema.Draft202012Validator:
    document = json.loads(schema.schema_text(kind))
    jsonschema.Draft202012Validator.check_schema(document)
    return jsonschema.Draft202012Validator(document)


def test_the_shipped_schemas_are_the_generated_ones():
    for kind in schema.SCHEMAS:
        shipped = (ROOT / "docs" / "schema" / f"{kind}.schema.json").read_text(encoding="utf-8")
        assert shipped == schema.schema_text(kind), f"python -m tools.schema --out docs/schema ({kind})"


@pytest.mark.parametrize("kind, file", [(kind, file) for kind, files in SHIPPED.items() for file in files])
def test_every_shipped_file_passes_its_schema(kind, file):
    text = (ROOT / file).read_text(encoding="utf-8")
    errors = [error.message for error in validator(kind).iter_errors(tomllib.loads(text))]
    assert not errors, errors
    if text.startswith("#:schema "):  # the editors' directive names this kind's shipped schema
        target = (ROOT / file).parent / text.splitlines()[0].removeprefix("#:schema ").strip()
        assert target.resolve() == (ROOT / "docs" / "schema" / f"{kind}.schema.json").resolve()


def test_every_file_the_inventory_makes_passes_its_schema(tmp_path):
    from inventory_helpers import made_files

    folder = made_files(tmp_path)
    kinds = {"omni-1.toml": "robot", "omni-2.toml": "robot", "omni-3.toml": "robot", "base.toml": "station"}
    for name, kind in {**kinds, "fleet.toml": "fleet"}.items():
        errors = [error.message for error in validator(kind).iter_errors(tomllib.loads((folder / name).read_text()))]
        assert not errors, (name, errors)


def test_a_camera_file_as_the_calibration_writes_it_passes_its_schema():
    text = camera_file_text(CameraModel().with_changes((2.0, 1.0), 1.02), ColorClasses(185, 50, 75, 30))
    assert not list(validator("camera").iter_errors(tomllib.loads(text)))


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ("speed_m_s = 0.4", "speed_ms = 0.4", "speed_ms", "unknown key"),
        ("robot_radius_m = 0.25", "robot_radius_m = -0.25", "safety.robot_radius_m", "must be > 0, got -0.25"),
        ('builtin = "paper"', 'builtin = "pentagon"', "formation.builtin", "unknown value 'pentagon'; expected one of"),
        ('name = "lab"', "name = 7", "name", "expected a string, got an integer"),
    ],
)
def test_a_mistake_is_refused_by_the_schema_and_by_the_robot_in_one_line(tmp_path, old, new, key, message):
    text = (ROOT / "examples" / "fleet.toml").read_text(encoding="utf-8")
    assert old in text
    (tmp_path / "fleet.toml").write_text(text.replace(old, new, 1))
    assert list(validator("fleet").iter_errors(tomllib.loads(text.replace(old, new, 1))))
    with pytest.raises(ConfigError) as caught:
        load_fleet_config(tmp_path / "fleet.toml")
    assert caught.value.key == key and message in str(caught.value) and "\n" not in str(caught.value)


def test_omni_fleet_schema_prints_one_kind_and_writes_them_all(tmp_path):
    def run(*arguments: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "tools.fleet", "schema", *arguments]
        return subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)

    printed = run("scenario")
    assert printed.returncode == 0, printed.stderr
    assert json.loads(printed.stdout)["title"] == "omniformation scenario file"
    written = run("--out", str(tmp_path / "schemas"))
    assert written.returncode == 0, written.stderr
    assert sorted(path.name for path in (tmp_path / "schemas").iterdir()) == sorted(
        f"{kind}.schema.json" for kind in schema.SCHEMAS
    )
    neither = run()
    assert neither.returncode == 2 and len(neither.stderr.strip().splitlines()) == 1, neither.stderr
    unknown = run("rocket")
    assert unknown.returncode == 2 and "invalid choice" in unknown.stderr

"""The configuration files the tools generate (tomli-w writes them): tomllib reads back what was
written, and the agents' own loader takes them."""

from __future__ import annotations

import tomllib

import tomli_w

from tools.sim import robot_file_text, robot_table


def test_a_generated_robot_file_reads_as_written():
    table = {
        "fleet": "fleet.toml",
        "robot": {"id": 1, "name": "omni-1"},
        "comms": {"listen": [], "connect": ["tcp/127.0.0.1:7447"], "multicast_scouting": False},
        "schedule": [{"shape": "triangle"}, {"shape": "column", "windows": {"2.p": [6.2, 7.7]}}],
    }
    assert tomllib.loads(tomli_w.dumps(table)) == table


def test_omni_sims_robot_files_are_the_tables_they_were_made_from():
    for robot in (0, 1, 2):
        assert tomllib.loads(robot_file_text(robot, 7447)) == robot_table(robot, 7447)

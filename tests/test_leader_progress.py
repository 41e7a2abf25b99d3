"""A restarted leader goes on from where its virtual vehicle was, not from s = 0."""

from __future__ import annotations

from pathlib import Path as FilePath

import pytest

from robot_agent.control.leader import LeaderMPC
from robot_agent.formation.leader_progress import LastRun, LeaderProgress
from robot_agent.geometry.path import Path


def test_the_progress_file_keeps_s_at_most_once_a_second(tmp_path):
    progress = LeaderProgress(tmp_path / "state")
    assert progress.read() is None
    progress.record(8.5, now=100.0)
    progress.record(9.0, now=100.5)  # too soon: not written
    assert LeaderProgress(tmp_path / "state").read().s == 8.5
    progress.record(9.2, now=101.0)
    assert LeaderProgress(tmp_path / "state").read().s == 9.2


def test_the_progress_file_keeps_the_followers_that_ran(tmp_path):
    progress = LeaderProgress(tmp_path)
    progress.record(8.5, now=100.0)
    assert LeaderProgress(tmp_path).read().followers == ()
    progress.record(8.5, now=101.0, followers=(2, 1))
    assert LeaderProgress(tmp_path).read() == LastRun(8.5, (1, 2))


@pytest.mark.parametrize(
    "text", ['{"s": 1.0}', '{"s": 1.0, "followers": "1"}', '{"s": 1.0, "followers": [1, true, -1, 1.5]}']
)
def test_a_progress_file_without_a_list_of_robot_ids_expects_no_follower(tmp_path, text):
    (tmp_path / "leader_s.json").write_text(text)
    assert LeaderProgress(tmp_path).read() == LastRun(1.0, ())


@pytest.mark.parametrize("text", ["", "{", '{"s": "far"}', '{"s": NaN}', '{"t": 1}', "[1]", '{"s": true}'])
def test_an_unreadable_progress_file_is_no_value(tmp_path, text):
    (tmp_path / "leader_s.json").write_text(text)
    assert LeaderProgress(tmp_path).read() is None


def test_a_leader_restarted_mid_path_starts_its_virtual_vehicle_where_it_stands():
    """The lemniscate at s = 20.1 m (on the second lap): projected near s = 0 (the old start),
    the virtual vehicle stood 2 m from the robot, which drove there at full wheel speed."""
    from robot_agent.config.robot import load_robot_config

    config = load_robot_config(FilePath(__file__).resolve().parent.parent / "examples" / "robot.toml")
    path = Path.lemniscate()
    s_last = 20.1
    x, y = path.point(s_last)
    theta = float(path.heading(s_last))
    mpc = LeaderMPC(path, config.control)
    assert mpc.reset((float(x), float(y), theta), s_guess=s_last) == pytest.approx(s_last, abs=0.01)
    near_start = mpc.reset((float(x), float(y), theta), s_guess=0.0)
    assert abs(near_start - s_last) > 1.0  # what the old start did

"""omni-sim end to end: three omni-agent processes on loopback Zenoh and simulated hardware."""

from __future__ import annotations

import json
from pathlib import Path as FilePath

import pytest

from tools import sim


def summary_of(out: FilePath) -> dict:
    return json.loads((out / "summary.json").read_text())


def rows(out: FilePath, robot: int) -> list[dict]:
    return [json.loads(line) for line in (out / "logs" / f"robot{robot}.jsonl").read_text().splitlines()]


def test_a_short_paper_run_keeps_the_formation_and_every_agent_exits_0(tmp_path, capsys):
    out = tmp_path / "run"
    assert sim.main(["--duration", "15", "--out", str(out)]) == 0
    summary = summary_of(out)
    assert [robot["exit_code"] for robot in summary["robots"]] == [0, 0, 0]
    assert [robot["role"] for robot in summary["robots"]] == ["leader", "follower", "follower"]
    # The acceptance bounds (paper scenario, noise and clock offsets on).
    assert summary["formation_error_rms_m"] <= 0.05 and summary["formation_error_max_m"] <= 0.15
    assert summary["min_robot_distance_m"] >= 0.5
    assert abs(summary["leader_speed_mean_mps"] - 0.4) <= 0.02
    leader = summary["robots"][0]
    assert leader["tracking_error_rms_m"] <= 0.03
    for robot in summary["robots"]:
        assert robot["localization_error_rms_m"] <= 0.03
        assert robot["plans_received"] > 100
    for figure in ("fig6_snapshots.png", "fig7_pose_errors.png", "fig8_velocities.png"):
        assert (out / figure).stat().st_size > 10_000
    assert "formation error RMS" in capsys.readouterr().out


def test_a_killed_leader_makes_the_followers_hold_and_omni_sim_fail(tmp_path, capsys):
    """Over a bad link (20 % plan loss, 50 ms latency) the leader is killed after 6 s."""
    out = tmp_path / "run"
    argv = ["--duration", "10", "--kill-leader-at", "6", "--loss", "0.2", "--latency", "50", "--out", str(out)]
    assert sim.main(argv) == 1
    err = capsys.readouterr().err
    assert "killed the leader" in err and "agents [0] did not stop cleanly" in err
    summary = summary_of(out)
    codes = {robot["id"]: robot["exit_code"] for robot in summary["robots"]}
    assert codes[0] != 0 and codes[1] == 0 and codes[2] == 0
    for robot in summary["robots"][1:]:
        lost = robot["plans_lost"] / (robot["plans_lost"] + robot["plans_received"])
        assert 0.1 < lost < 0.3, robot  # about the injected 20 %
    for follower in (1, 2):
        log = rows(out, follower)
        received = max(row["plans"] for row in log)
        last_plan = min(row["t"] for row in log if row["plans"] == received)  # when the last plan came
        holding = [row["t"] for row in log if row["state"] == "holding" and row["t"] > last_plan]
        # The plan timeout is 0.5 s; one cycle more to notice.
        assert holding and holding[0] - last_plan < 0.6
        assert all(row["state"] != "running" for row in log if row["t"] > holding[0])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--duration", "0"], "--duration must be > 0 s"),
        (["--duration", "-3"], "--duration must be > 0 s"),
        (["--loss", "1.5"], "--loss is in [0, 1)"),
        (["--latency", "-5"], "--latency in [0, 5000] ms"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    assert sim.main(argv) == 2
    assert message in capsys.readouterr().err

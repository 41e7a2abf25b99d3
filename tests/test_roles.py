"""The roles: one class each, one registry, one set of names on the wire and the command line."""

from __future__ import annotations

import pytest

from comms.messages import ROLE_NAMES, role_of
from robot_agent.cli import build_parser
from robot_agent.formation.roles import ROLES, FollowerRole, LeaderRole, RoleContext
from robot_agent.geometry import LEADER


def test_every_role_on_the_wire_has_its_class_and_its_command_line_choice():
    assert tuple(ROLES) == ROLE_NAMES
    assert all(ROLES[name].name == name for name in ROLE_NAMES)
    [role] = [action for action in build_parser()._actions if action.dest == "role"]
    assert tuple(role.choices) == ROLE_NAMES


def test_robot_0_leads_and_the_formation_slots_follow(paper):
    formation = paper
    assert role_of(LEADER) == LeaderRole.name
    assert all(role_of(slot) == FollowerRole.name for slot in formation.followers)
    assert LeaderRole.slot_problem(LEADER, formation) is None
    assert LeaderRole.slot_problem(1, formation) == "the leader is robot 0 (the formation's reference point)"
    assert all(FollowerRole.slot_problem(slot, formation) is None for slot in formation.followers)
    assert FollowerRole.slot_problem(LEADER, formation) is not None
    assert FollowerRole.slot_problem(9, formation) == f"the formation has followers {formation.followers}"


@pytest.mark.parametrize("role", ROLE_NAMES)
def test_the_command_line_refuses_a_robot_its_role_has_no_place_for(role, tmp_path, capsys):
    from agent_helpers import configs

    from robot_agent import cli

    leader, _ = configs(tmp_path)
    wrong = 1 if role == "leader" else 7
    code = cli.main(["--role", role, "--robot", str(wrong), "--config", str(leader), "--sim", "--duration", "1"])
    assert code == 2
    assert capsys.readouterr().err.startswith(f"omni-agent: --robot {wrong}: ")


def test_a_role_is_built_from_the_registry_with_one_context(tmp_path):
    import threading

    from agent_helpers import configs

    from comms.clock import FleetClock
    from comms.publisher import Identity
    from robot_agent.config.robot import load_robot_config

    _, follower_file = configs(tmp_path)
    config = load_robot_config(follower_file)
    cut = threading.Event()
    context = RoleContext(state_dir=tmp_path, plan_loss=0.1, plan_latency=0.02, plans_cut=cut)
    follower = ROLES["follower"].build(config, Identity.new("lab", 1), FleetClock(), (0.0, 0.0, 0.0), context)
    assert isinstance(follower, FollowerRole) and follower.is_follower
    assert (follower.plan_loss, follower.plan_latency) == (0.1, 0.02)
    assert follower.plans_cut is cut


class RecordingPublisher:
    """Stands in for the plan publisher: keeps what would go out."""

    def __init__(self) -> None:
        self.puts: list[dict] = []
        self.seq = 0

    def put(self, **fields) -> None:
        self.puts.append(fields)
        self.seq += 1


def test_deciding_publishes_nothing_the_leader_publishes_only_a_plan_it_drives(tmp_path):
    """A leader that holds because its NMPC could not control keeps solving (so the hold can
    end) but must not tell its followers a plan it does not drive: with no plan, a follower's
    plans go stale and it waits for its leader, as for any other hold of the leader. Solving
    and publishing are separate steps; the loop publishes only a solution it applied."""
    from agent_helpers import configs

    from comms.clock import FleetClock
    from comms.publisher import Identity
    from robot_agent.config.robot import load_robot_config, with_role_weights

    leader_file, _ = configs(tmp_path)
    config = with_role_weights(load_robot_config(leader_file), LEADER)
    context = RoleContext(state_dir=None, plan_loss=0.0, plan_latency=0.0, plans_cut=None)
    leader = ROLES["leader"].build(config, Identity.new("lab", 0), FleetClock(), (0.0, 0.0, 0.0), context)
    leader._plans = plans = RecordingPublisher()
    pose = (0.0, 0.0, 0.0)
    solution = leader.control(pose, 0.02, now=100.0)
    assert plans.puts == []
    leader.publish(solution, pose, 0.02, now=100.0)
    [plan] = plans.puts
    assert plan["stamp"] == 100.0 and plan["s"] == solution.s and plan["dt"] == 0.02
    assert plan["s_dot"] == [float(v) for v in solution.s_dot]

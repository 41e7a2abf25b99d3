"""The fleet's access control: Zenoh ACL rules keyed on the mTLS certificate's common name.

With mutual TLS every link is authenticated by a certificate from the fleet's CA, but any
certified member could otherwise publish anything. :func:`fleet_access_control` gives each Zenoh
instance of the fleet (robots, stations, a router) the Zenoh ``access_control`` configuration
that allows, for messages *coming in* from a remote instance, only what that member may send:

* robot 0 (the leader): plans (``leader/plan``), and the clock (``clock``: declare the queryable,
  reply to queries);
* robot i: its own state (``robot/i/state``) and its own liveliness token (``alive/i``);
* the stations: stop and resume (``cmd/operator``);
* every member: an emergency stop (``cmd/estop``), subscriptions, queries and liveliness
  queries (everyone may listen and ask the time).

Everything else coming in is denied (``default_permission: deny``); going out is allowed, since
each receiver judges what it takes. The messages themselves are checked again in-band
(:mod:`comms.receiver`: only the leader's plans, only operator ids' stop and resume), which is all
that protects a fleet without TLS.

Zenoh applies these rules per link, to the certificate of the instance at the other end: in the
robots' peer mesh that is the sender itself. Behind a router every message arrives from the
router, so there the router enforces them (the station's ``zenoh-router.json5``) and the robots,
in client mode, do not.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from comms import topics

# A certificate's common name as the fleet writes them down (also a member's host name).
COMMON_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
LISTEN = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]


def fleet_access_control(fleet: str, robots: Sequence[str], stations: Sequence[str]) -> dict:
    """The Zenoh ``access_control`` table for a fleet whose robot ``i`` has the certificate
    common name ``robots[i]`` (robot 0 is the leader) and whose stations have ``stations``."""
    if not robots:
        raise ValueError("access control needs the certificate common names of the robots (robot 0 first)")
    members = [*robots, *stations]
    if len(set(members)) != len(members):
        raise ValueError("every fleet member needs a certificate common name of its own")
    everything = topics.everything(fleet)
    rules = [
        _rule("out", "egress", ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"], [everything]),
        _rule("listen", "ingress", LISTEN, [everything]),
        _rule("emergency stop", "ingress", ["put"], [topics.emergency_stop(fleet)]),
        _rule("plans", "ingress", ["put"], [topics.leader_plan(fleet)]),
        _rule("clock", "ingress", ["declare_queryable", "reply"], [topics.clock(fleet)]),
        _rule("operator commands", "ingress", ["put"], [topics.command(fleet)]),
    ]  # fmt: skip
    subjects = [{"id": name, "cert_common_names": [name]} for name in members]
    policies = [
        {"id": "members", "rules": ["out", "listen", "emergency stop"], "subjects": members},
        {"id": "leader", "rules": ["plans", "clock"], "subjects": [robots[0]]},
    ]
    if stations:
        policies.append({"id": "stations", "rules": ["operator commands"], "subjects": list(stations)})
    for robot, name in enumerate(robots):
        own = f"robot {robot}"
        rules.append(_rule(f"{own} state", "ingress", ["put"], [topics.robot_state(fleet, robot)]))
        rules.append(_rule(f"{own} presence", "ingress", ["liveliness_token"], [topics.alive(fleet, robot)]))
        policies.append({"id": own, "rules": [f"{own} state", f"{own} presence"], "subjects": [name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": key_exprs}

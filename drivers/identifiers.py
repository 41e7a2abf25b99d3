"""The CAN identifiers a robot's bus carries, and the collisions among them (pure, no I/O).

On the bus of one robot: the host (this computer, CANopen node id ``host_id``, which sends NMT,
SYNC, the RxPDOs and its heartbeat) and the wheel drives at their node ids, each with the
COB-IDs of CiA 301's predefined connection set (EMCY, four TxPDOs and RxPDOs, the SDO channel,
the heartbeat). Two senders on one identifier are not an inconvenience but a hazard: a drive at
the host's node id sends, as its own heartbeat, the very frame the other drives watch to know
that the host's control loop runs, and they keep turning after the host died.
"""

from __future__ import annotations

from collections.abc import Sequence

from drivers import cia402

HOST_NODE_ID = 0x64
"""The host's node id (its heartbeat is 0x764): the default of the driver and of every robot file."""

BUS_WIDE = {"NMT": cia402.NMT_COB_ID, "SYNC": cia402.SYNC_COB_ID, "TIME": cia402.TIME_COB_ID}


def node_identifiers(node_id: int) -> dict[str, int]:
    """The COB-IDs of the predefined connection set of ``node_id`` (CiA 301), by service."""
    identifiers = {"EMCY": cia402.EMCY_BASE + node_id}
    for number, (tx, rx) in enumerate(zip(cia402.TPDO_BASES, cia402.RPDO_BASES, strict=True), start=1):
        identifiers[f"TxPDO{number}"] = tx + node_id
        identifiers[f"RxPDO{number}"] = rx + node_id
    identifiers["SDO response"] = cia402.SDO_TX_BASE + node_id
    identifiers["SDO request"] = cia402.SDO_RX_BASE + node_id
    identifiers["heartbeat"] = cia402.HEARTBEAT_BASE + node_id
    return identifiers


def identifier_problems(node_ids: Sequence[int], host_id: int = HOST_NODE_ID) -> list[str]:
    """Every collision the drives' node ids and the host's imply, one line each (empty: none).

    Node ids are 1..127; no two drives share one; and no COB-ID of a drive is another drive's,
    a bus-wide one (NMT, SYNC, TIME) or the host's heartbeat (a drive at the host's node id)."""
    problems = [f"node id {n} is outside 1..127" for n in node_ids if not 1 <= n <= 127]
    if problems:
        return problems
    host_heartbeat = cia402.HEARTBEAT_BASE + host_id
    owners: dict[int, str] = {cob_id: service for service, cob_id in BUS_WIDE.items()}
    owners[host_heartbeat] = "the host's heartbeat"
    for node_id in dict.fromkeys(node_ids):  # each node once: a repeated id is named below
        for service, cob_id in node_identifiers(node_id).items():
            owner = owners.setdefault(cob_id, f"node {node_id}'s {service}")
            if cob_id == host_heartbeat:
                problems.append(
                    f"node id {node_id} is the host's: its heartbeat 0x{cob_id:03X} is the one the drives watch "
                    "to know the host runs (it would keep them enabled after the host died); give the drive another id"
                )
            elif owner != f"node {node_id}'s {service}":
                problems.append(f"node {node_id}'s {service} 0x{cob_id:03X} is also {owner}")
    repeated = sorted({n for n in node_ids if list(node_ids).count(n) > 1})
    problems.extend(f"node id {n} is given to more than one drive" for n in repeated)
    return problems

"""The hazards of real EPOS4 drives, each shown on the strict simulated drives.

Every test here puts the driver in a situation a robot meets in the world (a host that crashed
at speed, a control loop that hangs, a drive that another master or a communication error
pushed out of OPERATION ENABLED, a drive whose settings do not match the robot file, ...) and
checks that no wheel turns on a setpoint that a running control loop did not send just now.
They run on python-can's virtual bus, and on SocketCAN vcan0 where the machine has it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid

import can
import numpy as np
import pytest
from can_helpers import (
    GEARING,
    RIG_TIMEOUTS,
    crash,
    drive_for,
    loop_running,
    new_bank,
    new_drives,
    reaches,
    scaled,
    standstill,
    wait_until,
)

from drivers import cia402
from drivers.can_bus import open_bus
from drivers.cia402 import State
from drivers.emcy import encode_emergency
from drivers.epos import EposBank
from drivers.epos_settings import EposOptions, configuration
from drivers.sim import SimulatedDrives
from drivers.wheel_drives import DriveError

# The bound after which a loop that stopped sending setpoints has its wheels at standstill:
# the drives' heartbeat consumer timeout, then the quick-stop ramp (README, "Drive safety").
JITTER_S = 0.25  # scheduling slack of the simulated drives' 4 ms clock thread on a loaded machine


def stop_bound(bank: EposBank, wheel_speed: float) -> float:
    options = bank.options
    return options.consumer_timeout_ms / 1000.0 + wheel_speed / options.quick_stop_deceleration


def fault_of(bank: EposBank, node_id: int, kind: str | None = None):
    return next((f for f in bank.read().faults if f.node_id == node_id and (kind is None or f.kind == kind)), None)


# -- start and the host heartbeat ---------------------------------------------------------------
def test_a_restart_after_a_crash_at_speed_turns_nothing_until_a_setpoint(bus_spec, drive_model):
    drive_bus = open_bus(bus_spec)
    drives = new_drives(drive_model, drive_bus).start()
    first = new_bank(drive_model, open_bus(bus_spec), gearing=GEARING, **RIG_TIMEOUTS)
    second = new_bank(drive_model, open_bus(bus_spec), gearing=GEARING, **RIG_TIMEOUTS)
    try:
        first.start()
        drive_for(first, [10.0, 10.0, 10.0], 0.3)
        assert np.all(drives.motor_velocities() > 1000.0)  # 10 rad/s at the wheel is 1146 rpm
        crash(first)  # no close(): the host died at speed
        second.start()  # systemd restarts the agent; no setpoint yet (a follower may wait seconds)
        peak = 0.0
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            peak = max(peak, float(np.max(np.abs(drives.motor_velocities()))))
            time.sleep(0.005)
        assert peak < 5.0, f"a wheel turned at {peak:.0f} rpm with no setpoint after the restart"
        for node_id in second.node_ids:
            assert second.nodes[node_id].sdo[cia402.TARGET_VELOCITY].raw == 0
    finally:
        second.close()
        second.bus.shutdown()
        drives.close()
        drive_bus.shutdown()


def test_start_acts_only_on_frames_that_arrive_after_it(bus_spec, master, drive_model):
    """The driver's bus was opened long before start() (the agent builds its hardware, then
    waits seconds for the fleet clock): its socket queued the drives' boot-ups from their power-on
    and an earlier master's SDO traffic. Before, start() took those boot-ups for the answer to its
    own NMT reset and read the old SDO responses as answers to its own requests ("Unexpected
    response 0x43"); a restart after a crash failed that way on vcan0."""
    drive_bus, host_bus = open_bus(bus_spec), open_bus(bus_spec)
    bank = new_bank(drive_model, host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    drives = new_drives(drive_model, drive_bus).start()
    statusword_read = bytes([0x43, 0x41, 0x60, 0x00, 0x37, 0x06, 0x00, 0x00])  # someone's upload of 0x6041
    for boot_ups in (False, True, False):  # old SDO traffic, the drives rebooting (power cycled), more traffic
        for _ in range(1000):
            for node_id in (1, 2, 3):
                master.send(cia402.SDO_TX_BASE + node_id, statusword_read)
        for node_id in (1, 2, 3) if boot_ups else ():
            master.send(cia402.HEARTBEAT_BASE + node_id, b"\x00")
    try:
        bank.start()
        # The drives, too, had all that traffic to read first: wait for the ramp, do not time it.
        assert wait_until(
            lambda: np.allclose(bank.read().speeds, 3.0, rtol=0.02),
            1.0,
            action=lambda: bank.set_wheel_speeds([3.0] * 3),
        )
    finally:
        bank.close()
        drives.close()
        drive_bus.shutdown()
        host_bus.shutdown()


def test_a_hung_loop_stops_the_wheels_within_the_heartbeat_timeout(rig):
    drives, bank = rig
    drive_for(bank, [10.0, 10.0, 10.0], 0.3)
    last_setpoint = time.monotonic()
    # The loop hangs (a deadlock, a blocked call, SIGSTOP): nothing calls the driver any more.
    assert wait_until(lambda: standstill(drives), timeout=2.0), "the wheels kept turning during the hang"
    stopped_after = time.monotonic() - last_setpoint
    assert stopped_after <= stop_bound(bank, 10.0) + scaled(JITTER_S)
    assert all(node.state is State.QUICK_STOP_ACTIVE for node in drives.nodes.values())


# -- drives that leave the state they were commanded into ----------------------------------------
def test_a_drive_that_leaves_operation_enabled_is_a_fault(rig, master):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    master.node(2).sdo[cia402.CONTROLWORD].raw = cia402.CW_DISABLE_VOLTAGE  # someone disabled it
    assert wait_until(
        lambda: fault_of(bank, 2, "state") is not None, 0.2, action=lambda: bank.set_wheel_speeds([5.0] * 3)
    )
    assert "SWITCH_ON_DISABLED" in fault_of(bank, 2, "state").message
    assert wait_until(
        lambda: all(abs(drives.nodes[n].velocity_rpm) < 5.0 for n in (1, 3)),
        1.0,
        action=lambda: (bank.read(), bank.set_wheel_speeds([5.0, 5.0, 5.0])),
    )


def test_a_drive_that_goes_pre_operational_is_a_fault_and_is_stopped_by_sdo(rig, master):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    master.node(3).nmt.send_command(cia402.NMT_PRE_OPERATIONAL)  # its PDOs are dead from now on

    def named() -> bool:  # its heartbeat says so, or (on a loaded machine, first) its TxPDOs stop
        fault = fault_of(bank, 3)
        return fault is not None and fault.kind in ("nmt", "feedback")

    assert wait_until(named, 1.0, action=lambda: bank.set_wheel_speeds([5.0, 5.0, 5.0]))
    if fault_of(bank, 3).kind == "nmt":
        assert "PRE-OPERATIONAL" in fault_of(bank, 3).message
    # Its RxPDOs no longer reach it, so only an SDO can stop it; all three stop.
    assert wait_until(
        lambda: standstill(drives), 1.5, action=lambda: (bank.read(), bank.set_wheel_speeds([5.0, 5.0, 5.0]))
    )
    assert drives.nodes[3].state is State.QUICK_STOP_ACTIVE


def test_a_drive_whose_txpdos_stop_is_a_fault(rig, master):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    # The loop runs on while a foreign master invalidates node 1's TxPDO 1 and 2 (its heartbeat
    # goes on, its feedback stops): the SDO transfers outlasted the drives' heartbeat timeout on
    # a loaded machine, and the heartbeat loss, not the feedback, was the fault. At the guest's
    # pace (scaled): at 100 Hz there its frames outran the simulated drives, and the foreign
    # master's SDO answer waited behind them past its timeout.
    with loop_running(bank, [5.0, 5.0, 5.0], period=scaled(0.01)):
        for number in (0, 1):
            cob_id = master.node(1).sdo[cia402.TPDO_PARAMETERS + number][1].raw
            master.node(1).sdo[cia402.TPDO_PARAMETERS + number][1].raw = cob_id | cia402.PDO_DISABLED
    assert wait_until(
        lambda: fault_of(bank, 1, "feedback") is not None, 1.5, action=lambda: bank.set_wheel_speeds([5.0, 5.0, 5.0])
    )
    assert wait_until(
        lambda: standstill(drives), 1.0, action=lambda: (bank.read(), bank.set_wheel_speeds([5.0, 5.0, 5.0]))
    )


def test_recovery_after_a_heartbeat_loss_restarts_communication(rig):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    bank.bus.stop_all_periodic_tasks()  # the host's heartbeat stops ...
    time.sleep(bank.options.consumer_timeout_ms / 1000.0)  # ... for as long as the drives wait
    # The EPOS4 reacts as 0x1029 = 0 and 0x6007 = 3 say: NMT pre-operational, quick stop.
    assert wait_until(
        lambda: all(node.nmt_state == cia402.NMT_STATE_PRE_OPERATIONAL for node in drives.nodes.values()), 0.4
    )
    assert wait_until(lambda: standstill(drives), 0.4)  # the quick-stop ramp
    assert any(f.code == 0x8130 for f in bank.read().faults)
    assert bank.fault_reset()
    assert bank.read().faults == ()
    # Driven again: the speeds are reached (0.3 s of ramp here; the guest's loop is slower).
    assert reaches(bank, [4.0] * 3), bank.read().speeds


def test_a_quick_stop_holds_the_motors_and_close_disables_them_at_standstill(rig):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    bank.quick_stop()
    assert wait_until(lambda: standstill(drives, 1.0), 1.0, action=lambda: bank.set_wheel_speeds([5.0, 5.0, 5.0]))
    # Option 6 (maxon's default): the motors stay powered at zero speed; the robot cannot roll.
    assert all(node.state is State.QUICK_STOP_ACTIVE for node in drives.nodes.values())
    assert all(node.nmt_state == cia402.NMT_STATE_OPERATIONAL for node in drives.nodes.values())
    bank.close()
    assert all(node.state is State.SWITCH_ON_DISABLED for node in drives.nodes.values())


# -- the drive's own settings, checked at start -------------------------------------------------
def poke(drives: SimulatedDrives, node_id: int, index: int, subindex: int, value: int) -> None:
    """Change a drive's parameter as EPOS Studio would have left it (stored, survives resets)."""
    drives.nodes[node_id].store(index, subindex, value)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: poke(d, 2, 0x60A9, 0, 0xFDB44700),
            r"EPOS node 2: 0x60A9 SI unit velocity is 0xFDB44700.*0x00B44700",
        ),
        (lambda d: poke(d, 1, 0x6080, 0, 3000), r"EPOS node 1: 0x6080 max motor speed is 3000 rpm.*0x607F.*4584"),
        (lambda d: poke(d, 3, 0x60C5, 0, 10000), r"EPOS node 3: 0x60C5 max acceleration is 10000 rpm/s.*0x6085.*22918"),
        (lambda d: d.set_encoder_resolution(2, 4096), r"EPOS node 2: 0x3000:05 main sensor resolution is 4096.*2000"),
        (lambda d: poke(d, 1, 0x3003, 1, 12), r"EPOS node 1: 0x3003 gear reduction is 12:1"),
        # max gear input speed 3000 rpm: the drive's max system speed 0x3000:06 follows it
        (lambda d: poke(d, 1, 0x3003, 3, 3000), r"EPOS node 1: 0x3000:06 max system speed is 3000 rpm.*4584"),
    ],
)
def test_a_settings_mismatch_refuses_the_start_in_one_line(buses, change, message):
    drive_bus, host_bus = buses
    drives = SimulatedDrives(drive_bus)
    change(drives)
    drives.start()
    bank = EposBank(host_bus, gearing=GEARING)
    try:
        with pytest.raises(DriveError, match=message) as info:
            bank.start()
        assert "\n" not in str(info.value)
        assert all(node.state is State.SWITCH_ON_DISABLED for node in drives.nodes.values())
    finally:
        bank.close()
        drives.close()


def test_a_generic_drive_whose_encoder_resolution_differs_is_refused_in_one_line(buses):
    """A generic drive keeps its resolution in 0x608F (increments per motor turns), the standard
    object; the EPOS4 in its own 0x3000:05 (the test above)."""
    drive_bus, host_bus = buses
    drives = new_drives("cia402", drive_bus)
    drives.set_encoder_resolution(2, 4096)
    drives.start()
    bank = new_bank("cia402", host_bus, gearing=GEARING)
    try:
        with pytest.raises(DriveError, match=r"CiA 402 node 2: 0x608F position encoder resolution is 4096 .*2000"):
            bank.start()
        assert all(node.state is State.SWITCH_ON_DISABLED for node in drives.nodes.values())
    finally:
        bank.close()
        drives.close()


@pytest.mark.parametrize(("drive_unit", "stated"), [("rpm", "increments_per_s"), ("increments_per_s", "rpm")])
def test_a_wrong_velocity_unit_is_a_fault_as_soon_as_the_wheels_turn(buses, drive_unit, stated):
    """The robot file states the generic drive's velocity unit, and its EDS has no 0x60A9 to check
    it by. Stated wrong, every setpoint is 33 times too fast or too slow (2000 increments per
    turn / 60), and the driver, converting the drive's reports back with the same wrong unit, saw
    the wheels at the speeds it asked for. Now the reported speed is compared with the encoder
    (the position is in increments in either unit): a fault within a window, and all wheels stop."""
    drive_bus, host_bus = buses
    drives = SimulatedDrives(drive_bus, model="cia402", velocity_unit=drive_unit).start()
    bank = new_bank("cia402", host_bus, gearing=GEARING, velocity_unit=stated, **RIG_TIMEOUTS)
    try:
        bank.start()
        faults = lambda: [f for f in bank.read().faults if f.kind == "velocity"]  # noqa: E731
        assert wait_until(lambda: faults(), 2.0, action=lambda: bank.set_wheel_speeds([1.0] * 3))
        assert f"velocity_unit = {stated!r}" in faults()[0].message
        assert wait_until(lambda: standstill(drives), 2.0, action=lambda: bank.set_wheel_speeds([1.0] * 3))
    finally:
        bank.close()
        drives.close()


def test_the_right_velocity_unit_raises_no_disagreement_through_ramps_and_reversals(buses):
    """The same check does not fault a drive in its stated unit: full ramps up, a reversal at
    full speed, and a quick stop, with a busy host (the test's own polling)."""
    drive_bus, host_bus = buses
    drives = new_drives("cia402", drive_bus).start()
    bank = new_bank("cia402", host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    try:
        bank.start()
        for speeds in ([30.0, -30.0, 5.0], [-30.0, 30.0, -5.0], [0.5, 0.5, 0.5], [0.0, 0.0, 0.0]):
            drive_for(bank, speeds, 0.5)
        assert bank.read().faults == ()
    finally:
        bank.close()
        drives.close()


def test_a_stalled_host_thread_raises_no_velocity_disagreement(rig):
    """The speed/encoder check integrates the reported speed over time. Timed by when the host's
    bus thread handled each report, a stall of that thread (0.3 s here; the emulated guest and a
    flood of EMCYs made them) put its whole length into the first report after it, against one
    SYNC period of encoder travel: 7-26 times apart, a false fault that stopped the robot in the
    systemd guest. Timed by the frames' own timestamps (when the drive sent them) it holds."""
    _drives, bank = rig
    assert reaches(bank, [8.0, 8.0, 8.0], timeout=2.0)
    stalled = []

    def stall(_can_id, _data, _timestamp) -> None:
        if not stalled:
            stalled.append(True)
            time.sleep(0.3)

    bank.network.subscribe(cia402.TPDO_BASES[0] + 1, stall)
    drive_for(bank, [8.0, 8.0, 8.0], 1.0)
    assert stalled and bank.read().faults == (), bank.read().faults


def test_a_slow_loop_that_starts_and_stops_raises_no_velocity_disagreement(rig):
    """A loop at 5 Hz (the emulated guest's pace) asks for a report every 0.2 s and a speed every
    0.4 s: a speed sampled just after a start, integrated over the window as if the wheel had
    turned at it all along, made 5.4 times the encoder's travel, and a sample just before a stop
    0.23 times: false faults that stopped the systemd guest's robots. Only steady windows count."""
    _drives, bank = rig
    for _ in range(4):
        drive_for(bank, [10.0, -10.0, 10.0], 0.9, period=0.2)
        drive_for(bank, [0.0, 0.0, 0.0], 0.9, period=0.2)
    assert bank.read().faults == (), bank.read().faults


def test_a_swapped_drive_is_refused_by_its_serial_number(buses, drive_model):
    drive_bus, host_bus = buses
    drives = new_drives(drive_model, drive_bus)
    expected = tuple(drives.nodes[n].serial_number for n in (1, 2, 3))
    drives.swap_drives(1, 3)
    drives.start()
    bank = new_bank(drive_model, host_bus, gearing=GEARING, serial_numbers=expected)
    try:
        with pytest.raises(
            DriveError, match=rf"(EPOS|CiA 402) node 1: serial number {expected[2]}, .* expect {expected[0]} "
        ):
            bank.start()
        assert all(node.state is State.SWITCH_ON_DISABLED for node in drives.nodes.values())
    finally:
        bank.close()
        drives.close()
    right = new_bank(drive_model, host_bus, gearing=GEARING, serial_numbers=(expected[2], expected[1], expected[0]))
    drives = new_drives(drive_model, drive_bus)
    drives.swap_drives(1, 3)
    drives.start()
    try:
        right.start()
        assert right.read().enabled
    finally:
        right.close()
        drives.close()


# -- EMCY, malformed frames, error frames ---------------------------------------------------------
def test_a_warning_emcy_is_logged_and_does_not_stop(epos_rig, master, caplog):
    """maxon's table says which of the EPOS4's codes are warnings."""
    _drives, bank = epos_rig
    drive_for(bank, [4.0, 4.0, 4.0], 0.2)
    with caplog.at_level(logging.WARNING, logger="drivers.cia402_drives"):
        master.send(cia402.EMCY_BASE + 2, encode_emergency(0xFF01, 0x00))  # system overloaded: a warning
        drive_for(bank, [4.0, 4.0, 4.0], 0.3)
    assert bank.read().faults == ()
    assert "0xFF01" in caplog.text and "system overloaded" in caplog.text.lower()
    np.testing.assert_allclose(bank.read().speeds, 4.0, rtol=0.02)
    master.send(cia402.EMCY_BASE + 2, encode_emergency(0x8611, 0x80))  # following error: an error
    assert wait_until(lambda: any(f.code == 0x8611 for f in bank.read().faults), 1.0)
    assert "following error" in fault_of(bank, 2, "emcy").message.lower()


def test_a_generic_drive_has_no_warnings_its_every_emcy_stops_the_wheels(buses, master):
    """A generic CiA 402 drive sends the EPOS4's "system overloaded" warning code 0xFF01: CiA 301
    makes every code of the 0xFFxx class device specific, so what it means is the vendor's, and
    no document of this drive says it is harmless. Taken as maxon's warning, the wheels turned on
    (the EPOS4's table had named the code for every drive); now it is an error of its class."""
    drives, bank = _generic_rig(buses)
    try:
        drive_for(bank, [4.0, 4.0, 4.0], 0.2)
        master.send(cia402.EMCY_BASE + 2, encode_emergency(0xFF01, 0x00))
        assert wait_until(lambda: fault_of(bank, 2, "emcy") is not None, 1.0)
        assert "device specific error 0xFF01" in fault_of(bank, 2, "emcy").message
        assert bank.read().warnings == ()
        assert wait_until(lambda: standstill(drives), 1.0, action=lambda: bank.set_wheel_speeds([4.0] * 3))
    finally:
        bank.close()
        drives.close()


def _generic_rig(buses):
    drive_bus, host_bus = buses
    drives = new_drives("cia402", drive_bus).start()
    bank = new_bank("cia402", host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    bank.start()
    return drives, bank


@pytest.mark.parametrize(
    ("can_id", "data", "words"),
    [
        (cia402.EMCY_BASE + 2, b"\x10\x23", "malformed EMCY"),
        (cia402.HEARTBEAT_BASE + 3, b"", "malformed heartbeat"),
    ],
)
def test_a_malformed_frame_from_a_drive_is_a_fault(rig, master, can_id, data, words):
    drives, bank = rig
    drive_for(bank, [4.0, 4.0, 4.0], 0.2)
    master.send(can_id, data)
    assert wait_until(lambda: any(words in f.message for f in bank.read().faults), 1.0)
    assert wait_until(lambda: standstill(drives), 1.0, action=lambda: bank.set_wheel_speeds([4.0, 4.0, 4.0]))


CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_RX_WARNING = 0x04


@pytest.mark.parametrize(
    ("error_class", "data", "stops"),
    [
        (CAN_ERR_BUSOFF, bytes(8), True),
        (CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0]), True),
        (CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 0, 0]), False),
    ],
    ids=["bus-off", "error-passive", "warning"],
)
def test_error_frames_bus_off_and_error_passive_stop_the_robot(error_class, data, stops, drive_model):
    # Virtual bus only: SocketCAN error frames come from the CAN controller, not from a peer.
    spec = f"virtual:{uuid.uuid4().hex}"
    drive_bus, host_bus, controller = open_bus(spec), open_bus(spec), open_bus(spec)
    drives = new_drives(drive_model, drive_bus).start()
    bank = new_bank(drive_model, host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    try:
        bank.start()
        drive_for(bank, [4.0, 4.0, 4.0], 0.2)
        controller.send(can.Message(arbitration_id=error_class, data=data, is_error_frame=True))
        drive_for(bank, [4.0, 4.0, 4.0], 0.2)
        faults = [f for f in bank.read().faults if f.kind == "bus"]
        if stops:
            assert faults and ("bus-off" in faults[0].message or "error-passive" in faults[0].message)
            assert standstill(drives)
        else:
            assert faults == []
            np.testing.assert_allclose(bank.read().speeds, 4.0, rtol=0.02)
    finally:
        bank.close()
        drives.close()
        for bus in (drive_bus, host_bus, controller):
            bus.shutdown()


def test_the_drive_configuration_writes_no_cyclic_synchronous_mode():
    bus = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        writes = configuration(EposOptions())
        with pytest.raises(TypeError):
            EposBank(bus, cyclic_synchronous=True)
    finally:
        bus.shutdown()
    assert (cia402.MODES_OF_OPERATION, 0, cia402.PROFILE_VELOCITY_MODE) in writes
    assert (cia402.QUICK_STOP_OPTION, 0, 6) in writes
    assert (cia402.ABORT_CONNECTION_OPTION, 0, 3) in writes
    assert any(index == 0x1029 for index, _, _ in writes)


def test_the_host_heartbeat_is_sent_by_the_control_loop_itself(rig, master):
    _, bank = rig
    seen = []
    master.network.subscribe(cia402.HEARTBEAT_BASE + bank.options.host_id, lambda *a: seen.append(time.monotonic()))
    time.sleep(0.3)
    assert seen == [], "a host heartbeat went out although no control cycle ran"
    # A control loop for a while: 0.3 s (times the computer's slowness; a fixed 0.3 s of wall time
    # saw only two heartbeats in the emulated guest at full load).
    drive_for(bank, [0.0, 0.0, 0.0], scaled(0.3))
    assert len(seen) >= 3


# -- identifiers, non-finite setpoints, EMCY storms -------------------------------------------------
def test_a_drive_on_the_host_node_id_is_refused_before_anything_is_sent(drive_model):
    bus = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        with pytest.raises(ValueError, match="node id 100 is the host's: its heartbeat 0x764"):
            new_bank(drive_model, bus, node_ids=(1, 100, 3))
    finally:
        bus.shutdown()


def foreign_host_heartbeat(bus_spec: str, period: float = 0.05):
    """Another device on the bus that sends the host's heartbeat (0x764) every ``period``: a
    second host, or a drive set to node id 100; stop it with the returned event."""
    bus, stop = open_bus(bus_spec), threading.Event()
    frame = can.Message(arbitration_id=cia402.HEARTBEAT_BASE + 0x64, data=[5], is_extended_id=False)

    def run() -> None:
        while not stop.wait(period):
            bus.send(frame)
        bus.shutdown()

    threading.Thread(target=run, daemon=True).start()
    return stop


def test_start_is_refused_while_someone_else_sends_the_host_heartbeat(buses, bus_spec, drive_model):
    drive_bus, host_bus = buses
    drives = new_drives(drive_model, drive_bus).start()
    stop = foreign_host_heartbeat(bus_spec)
    bank = new_bank(drive_model, host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    try:
        # Were it accepted, those heartbeats would keep the drives enabled after this host died.
        with pytest.raises(DriveError, match=r"someone else on the bus sends the host's heartbeat 0x764"):
            bank.start()
        assert standstill(drives)
    finally:
        stop.set()
        bank.close()
        drives.close()


def test_a_second_host_heartbeat_that_appears_while_commanding_stops_the_wheels(rig, bus_spec):
    drives, bank = rig
    drive_for(bank, [4.0, 4.0, 4.0], 0.2)
    stop = foreign_host_heartbeat(bus_spec)
    try:
        assert wait_until(
            lambda: any(f.kind == "identifier" for f in bank.read().faults),
            1.0,
            action=lambda: bank.set_wheel_speeds([4.0, 4.0, 4.0]),
        )
        assert wait_until(lambda: standstill(drives), 1.0, action=lambda: bank.set_wheel_speeds([4.0, 4.0, 4.0]))
    finally:
        stop.set()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_one_non_finite_wheel_speed_stops_every_wheel_and_is_a_fault(rig, bad):
    drives, bank = rig
    assert reaches(bank, [6.0, 6.0, 6.0])
    bank.set_wheel_speeds([bad, 1.0, -1.0])
    (fault,) = [f for f in bank.read().faults if f.kind == "setpoint"]
    assert "non-finite wheel speed" in fault.message
    assert wait_until(lambda: standstill(drives), 1.0, action=lambda: bank.set_wheel_speeds([1.0, 1.0, 1.0]))


def test_an_emcy_storm_keeps_a_bounded_history_and_a_rate_limited_log(epos_rig, master, caplog):
    _drives, bank = epos_rig  # the EPOS4's warnings: a storm that does not stop the wheels
    bursts, burst = 40, 50  # 2000 warnings, in bursts that a SocketCAN socket's buffers take whole
    began = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="drivers.cia402_drives"):
        for sent in range(burst, bursts * burst + 1, burst):
            for _ in range(burst):
                master.send(cia402.EMCY_BASE + 2, encode_emergency(0xFF01, 0x00))  # warnings: the wheels turn on
            keep_driving = lambda: bank.set_wheel_speeds([1.0] * 3)  # noqa: E731
            assert wait_until(lambda n=sent: bank.emcy_count(2) >= n, 2.0, action=keep_driving)
    storm_s = time.monotonic() - began
    assert bank.emcy_count(2) == bursts * burst
    node = bank.nodes[2]
    assert len(node.emcy.log) <= 16 and len(node.emcy.active) <= 16
    assert len(bank.read().warnings) <= 10
    lines = [r for r in caplog.records if "0xFF01" in r.getMessage()]
    assert 1 <= len(lines) <= 1 + int(storm_s / 5.0), [r.getMessage() for r in lines]  # one per 5 s at most
    assert bank.read().faults == ()

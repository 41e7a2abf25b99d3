"""The simulated drives are at least as strict as real ones (CiA 301, CiA 402, the drive's own
dictionary): the EPOS4 with maxon's DCF, and the generic CiA 402 drive with its EDS.

These tests talk to the simulated drives as a foreign CANopen master would (canopen
``RemoteNode`` with the drive's dictionary, never the project's driver), so what they check is
the simulation, not our use of it. The tests of what only maxon's drive has (its DCF's limits,
its warnings, its own objects) take the EPOS4 alone; the generic drive counts in rpm here, so that
both read alike (its other unit is driven through the driver in tests/test_drive_safety.py).
"""

from __future__ import annotations

import struct
import time

import canopen
import numpy as np
import pytest
from can_helpers import wait_until

from drivers import cia402
from drivers.cia402 import State, state_of
from drivers.sim import FRAME_STEP_S, MODELS, MotorSettings, SimulatedDrives


def one_drive(drive_bus, model: str, **options) -> SimulatedDrives:
    return SimulatedDrives(drive_bus, node_ids=(1,), model=model, velocity_unit="rpm", **options).start()


@pytest.fixture
def drive(buses, master, drive_model):
    """One simulated drive of each model (node 1) and a foreign master's RemoteNode for it."""
    drive_bus, _ = buses
    drives = one_drive(drive_bus, drive_model)
    yield drives.nodes[1], master.node(1, MODELS[drive_model]), master
    drives.close()


@pytest.fixture
def epos_drive(buses, master):
    """One simulated EPOS4 (node 1) and a foreign master's RemoteNode for it."""
    drive_bus, _ = buses
    drives = one_drive(drive_bus, "epos4")
    yield drives.nodes[1], master.node(1), master
    drives.close()


def stored(entry) -> int:
    """What a dictionary entry holds at power-on: its ParameterValue, else its DefaultValue."""
    return entry.value if entry.value is not None else entry.default


def enable(node: canopen.RemoteNode) -> None:
    node.nmt.send_command(cia402.NMT_START)
    for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
        node.sdo[cia402.CONTROLWORD].raw = controlword
    assert state_of(node.sdo[cia402.STATUSWORD].raw) is State.OPERATION_ENABLED


def abort_code(write) -> int:
    with pytest.raises(canopen.SdoAbortedError) as info:
        write()
    return info.value.code


def test_reset_communication_restores_the_communication_objects(drive):
    simulated, node, master = drive
    node.sdo[cia402.PRODUCER_HEARTBEAT].raw = 20
    node.sdo[cia402.CONSUMER_HEARTBEAT][1].raw = (0x64 << 16) | 250
    node.sdo[cia402.TPDO_PARAMETERS][1].raw = 0xC0000181
    node.sdo[cia402.TPDO_MAPPING][0].raw = 0
    node.sdo[cia402.PROFILE_ACCELERATION].raw = 1234  # an application object: kept
    master.reset_communication(1)
    assert node.sdo[cia402.PRODUCER_HEARTBEAT].raw == 0
    assert node.sdo[cia402.CONSUMER_HEARTBEAT][1].raw == 0
    dcf = node.object_dictionary  # the values the drive's dictionary stores
    cob_id = node.sdo[cia402.TPDO_PARAMETERS][1].raw
    assert cob_id == stored(dcf[cia402.TPDO_PARAMETERS][1]) and cob_id & ~cia402.PDO_NO_RTR == 0x181
    assert node.sdo[cia402.TPDO_MAPPING][0].raw == stored(dcf[cia402.TPDO_MAPPING][0])
    assert node.sdo[cia402.PROFILE_ACCELERATION].raw == 1234
    assert simulated.nmt_state == cia402.NMT_STATE_PRE_OPERATIONAL


def test_reset_communication_keeps_a_running_motor_running(drive):
    # The hazard of a restart: NMT reset communication does not touch 0x60FF or the CiA 402 state.
    simulated, node, master = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 800
    assert wait_until(lambda: abs(simulated.velocity_rpm - 800) < 10, 1.0)
    master.reset_communication(1)
    time.sleep(0.1)
    assert simulated.state is State.OPERATION_ENABLED and abs(simulated.velocity_rpm - 800) < 10
    assert node.sdo[cia402.TARGET_VELOCITY].raw == 800


def test_after_a_reset_node_the_motor_runs_the_restored_setpoint_not_the_last_one(drive):
    """The simulated motors keep the parameters they read (target, limits, ramps) until they are
    written again; a reset node rewrites the whole dictionary behind the writes' back. A drive
    re-enabled after it must run what 0x60FF holds then (0), not the 800 rpm of before."""
    simulated, node, _ = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 800
    assert wait_until(lambda: abs(simulated.velocity_rpm - 800) < 10, 1.0)
    node.nmt.send_command(cia402.NMT_RESET_NODE)
    assert wait_until(lambda: simulated.nmt_state == cia402.NMT_STATE_PRE_OPERATIONAL, 1.0)
    assert wait_until(lambda: abs(simulated.velocity_rpm) < 10, 3.0)  # unpowered, it coasted down
    enable(node)
    assert node.sdo[cia402.TARGET_VELOCITY].raw == 0
    time.sleep(0.2)
    assert abs(simulated.velocity_rpm) < 1.0


@pytest.mark.parametrize(
    ("behaviour", "nmt_after"),
    [(0, cia402.NMT_STATE_PRE_OPERATIONAL), (1, cia402.NMT_STATE_OPERATIONAL), (2, cia402.NMT_STATE_STOPPED)],
)
@pytest.mark.parametrize(
    ("option", "state_after"),
    [(1, State.FAULT), (2, State.SWITCH_ON_DISABLED), (3, State.QUICK_STOP_ACTIVE)],
)
def test_a_heartbeat_loss_reacts_as_0x6007_and_0x1029_say(drive, behaviour, nmt_after, option, state_after):
    simulated, node, master = drive
    node.sdo[0x1029][1].raw = behaviour
    node.sdo[cia402.ABORT_CONNECTION_OPTION].raw = option
    node.sdo[cia402.CONSUMER_HEARTBEAT][1].raw = (0x64 << 16) | 100
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 600
    emcys = []
    node.emcy.add_callback(emcys.append)
    for _ in range(5):  # the host's heartbeat, then silence
        master.send(cia402.HEARTBEAT_BASE + 0x64, bytes([cia402.NMT_STATE_OPERATIONAL]))
        time.sleep(0.02)
    assert wait_until(lambda: simulated.state is state_after, 1.0)
    assert simulated.nmt_state == nmt_after
    assert wait_until(lambda: any(e.code == 0x8130 for e in emcys), 0.5)
    assert node.sdo[cia402.ERROR_CODE].raw == 0x8130
    assert node.sdo[cia402.ERROR_REGISTER].raw & 0x10  # communication error


def test_pdos_are_dead_outside_operational(drive):
    simulated, node, master = drive
    enable(node)
    node.nmt.send_command(cia402.NMT_PRE_OPERATIONAL)
    time.sleep(0.05)
    master.send(cia402.RPDO_BASES[0] + 1, struct.pack("<H", cia402.CW_DISABLE_VOLTAGE))
    time.sleep(0.05)
    assert simulated.state is State.OPERATION_ENABLED  # the RxPDO did not arrive


def test_sdo_writes_follow_the_dictionary_limits(epos_drive):
    drive = epos_drive  # maxon's own: the DCF's limits
    _, node, _ = drive
    assert abort_code(lambda: setattr(node.sdo[cia402.TARGET_VELOCITY], "raw", 200_000)) == 0x06090030
    assert abort_code(lambda: setattr(node.sdo[0x6080], "raw", 0)) == 0x06090030  # LowLimit 1
    assert abort_code(lambda: setattr(node.sdo[cia402.RPDO_MAPPING][0], "raw", 13)) == 0x06090030  # 0..12
    assert abort_code(lambda: node.sdo.download(cia402.MODES_OF_OPERATION, 0, b"\x03\x00")) == 0x06070010
    assert abort_code(lambda: node.sdo.upload(0x6090, 0)) == 0x06020000
    node.sdo[cia402.TARGET_VELOCITY].raw = 100_000  # HighLimit itself is fine


def test_a_valid_pdo_cannot_be_remapped_and_a_mapping_fits_64_bits(epos_drive):
    drive = epos_drive  # maxon's own: the DCF's mappable objects
    _, node, _ = drive
    mapping, parameters = node.sdo[cia402.RPDO_MAPPING], node.sdo[cia402.RPDO_PARAMETERS]
    assert not parameters[1].raw & cia402.PDO_DISABLED  # RxPDO 1 is valid, as the DCF has it
    assert abort_code(lambda: setattr(mapping[0], "raw", 0)) == 0x08000022
    assert abort_code(lambda: setattr(parameters[1], "raw", 0x222)) == 0x06090030  # new id while valid
    parameters[1].raw = 0x80000201  # invalid first: then it may be changed
    mapping[0].raw = 0
    mapping[1].raw = (cia402.CONTROLWORD << 16) | 16
    mapping[2].raw = (cia402.TARGET_VELOCITY << 16) | 32
    mapping[3].raw = (cia402.VELOCITY_ACTUAL << 16) | 32  # not mappable into an RxPDO
    assert abort_code(lambda: setattr(mapping[0], "raw", 3)) in (0x06040041, 0x06040042)
    mapping[3].raw = (cia402.PROFILE_ACCELERATION << 16) | 32  # 16 + 32 + 32 = 80 bits
    assert abort_code(lambda: setattr(mapping[0], "raw", 3)) == 0x06040042
    mapping[0].raw = 2
    assert abort_code(lambda: setattr(mapping[1], "raw", 0)) == 0x08000022  # sub 0 must be 0 first
    parameters[1].raw = 0x201


def test_a_device_fault_switches_the_power_stage_off(drive):
    simulated, node, _ = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 1000
    assert wait_until(lambda: abs(simulated.velocity_rpm - 1000) < 10, 1.0)
    simulated.inject_error(0x2310)  # overcurrent: "secure movement no longer possible"
    assert simulated.state is State.FAULT and not simulated.powered
    time.sleep(0.06)  # a quick-stop ramp (10000 rpm/s) would have stopped it by now; it coasts
    assert simulated.velocity_rpm > 300.0
    assert not node.sdo[cia402.STATUSWORD].raw & cia402.SW_VOLTAGE_ENABLED


def test_a_following_error_ramps_down_as_0x605e_says_and_a_warning_changes_nothing(epos_drive):
    drive = epos_drive  # maxon's own: its warnings
    simulated, node, _ = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 600
    assert wait_until(lambda: abs(simulated.velocity_rpm - 600) < 10, 1.0)
    simulated.inject_error(0xFF01)  # system overloaded: a warning
    time.sleep(0.05)
    assert simulated.state is State.OPERATION_ENABLED
    assert node.sdo[cia402.STATUSWORD].raw & cia402.SW_WARNING
    simulated.inject_error(0x8611)  # following error: fault reaction 0x605E = 2, quick-stop ramp
    assert simulated.state is State.FAULT_REACTION_ACTIVE and simulated.powered
    assert wait_until(lambda: simulated.state is State.FAULT, 1.0)
    assert abs(simulated.velocity_rpm) < 1.0


def test_velocity_feedback_is_quantized_and_noisy(drive):
    simulated, node, _ = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 700
    assert wait_until(lambda: abs(simulated.velocity_rpm - 700) < 1, 1.0)
    readings = [node.sdo[cia402.VELOCITY_ACTUAL].raw for _ in range(30)]
    assert all(isinstance(value, int) for value in readings)
    assert len(set(readings)) > 1  # noise
    assert abs(np.mean(readings) - 700) < 3


def test_the_dictionary_agrees_with_the_simulated_motor(buses, master):
    drive_bus, _ = buses
    drives = SimulatedDrives(drive_bus, node_ids=(1,), motor=MotorSettings(encoder_counts_per_turn=4096)).start()
    try:
        node = master.node(1)
        assert node.sdo[0x3000][5].raw == 4096  # main sensor resolution [increments / turn]
        assert node.sdo[0x3010][1].raw == 1024  # encoder pulses (four increments each)
        assert node.sdo[0x6080].raw == node.sdo[0x3000][6].raw == drives.nodes[1].motor.max_motor_speed_rpm
        assert node.sdo[0x60C5].raw == drives.nodes[1].motor.max_acceleration_rpm_s
        assert node.sdo[0x3003][1].raw == node.sdo[0x3003][2].raw == 1  # no gear configured in the drive
        assert node.sdo[0x60A9].raw == 0x00B44700  # velocities in rpm
    finally:
        drives.close()


def test_a_foreign_master_drives_it_with_canopens_own_pdo_configuration(epos_drive):
    drive = epos_drive  # maxon's own: its default option codes, its vendor id
    simulated, node, master = drive
    node.tpdo.read()
    node.rpdo.read()
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(cia402.CONTROLWORD)
    node.rpdo[1].add_variable(cia402.TARGET_VELOCITY)
    node.rpdo[1].trans_type = 255
    node.rpdo[1].enabled = True
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(cia402.STATUSWORD)
    node.tpdo[1].add_variable(cia402.VELOCITY_ACTUAL)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.rpdo.save()
    node.tpdo.save()
    enable(node)
    node.rpdo[1]["Controlword"].raw = cia402.CW_ENABLE_OPERATION
    node.rpdo[1]["Target velocity"].raw = 600
    node.rpdo[1].transmit()

    def sync_and_read() -> int:
        master.network.sync.transmit()
        node.tpdo[1].wait_for_reception(0.5)
        return node.tpdo[1]["Velocity actual value"].raw

    assert wait_until(lambda: abs(sync_and_read() - 600) < 10, 1.5)
    assert state_of(node.tpdo[1]["Statusword"].raw) is State.OPERATION_ENABLED
    node.rpdo[1]["Controlword"].raw = cia402.CW_QUICK_STOP
    node.rpdo[1].transmit()
    assert wait_until(lambda: abs(sync_and_read()) < 3, 1.0)
    assert node.sdo[cia402.QUICK_STOP_OPTION].raw == 6  # maxon's default: stay in QUICK STOP ACTIVE
    assert simulated.state is State.QUICK_STOP_ACTIVE
    assert node.sdo[cia402.IDENTITY][1].raw == 0xFB  # maxon's vendor id, from the real dictionary


@pytest.mark.parametrize("bus_spec", ["virtual"], indirect=True)  # the simulation's clock, not the bus
def test_a_stall_of_the_simulation_does_not_stop_the_motor(drive):
    """A whole-machine stall (50-150 ms here, seen every two minutes) delays the simulation's
    thread, not a real motor: after it, the encoder has counted the whole time at speed. (It used
    to cap a step at 50 ms, and omni-calibrate measured 5 % too few counts after a stall.)"""
    simulated, node, _ = drive
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 600
    assert wait_until(lambda: abs(simulated.velocity_rpm - 600) < 5, 2.0)
    advance, stalled = simulated.advance, []

    def stalling_advance(gap: float, end: float) -> None:
        if not stalled:
            stalled.append(gap)
            time.sleep(0.3)  # the thread does not run, as in a stall of the whole machine
        advance(gap, end)

    simulated.advance = stalling_advance
    start, before = time.monotonic(), simulated.position
    assert wait_until(lambda: len(stalled) == 1 and time.monotonic() - start > 0.8, 3.0)
    elapsed, counted = time.monotonic() - start, simulated.position - before
    expected = 600 / 60 * simulated.motor.encoder_counts_per_turn * elapsed
    assert counted == pytest.approx(expected, rel=0.03)


def test_a_tpdo_reconfigured_in_operation_is_sent_as_configured_from_the_next_sync(drive):
    """The simulation keeps its synchronous TPDOs in a table (reading 0x1800-0x1A03 on every SYNC
    was half of its bus thread's time); every stored write of that configuration, and a reset,
    must show at the next SYNC: a TPDO disabled falls silent, remapped it carries the new
    objects, with transmission type 2 it comes every second SYNC, and after a reset it is the
    dictionary's again."""
    _, node, master = drive
    frames: list[bytes] = []
    master.network.subscribe(cia402.TPDO_BASES[0] + 1, lambda _id, data, _t: frames.append(bytes(data)))

    def lengths_after(syncs: int) -> list[int]:
        frames.clear()
        for _ in range(syncs):
            master.network.sync.transmit()
        # An SDO answer comes after the TPDOs of every SYNC before it (one bus, one thread on
        # each side, in order): the frames are all in once it is.
        assert node.sdo[cia402.STATUSWORD].raw is not None
        return [len(frame) for frame in frames]

    def configure(objects: list[int], transmission: int) -> None:
        node.tpdo[1].clear()
        for index in objects:
            node.tpdo[1].add_variable(index)
        node.tpdo[1].trans_type = transmission
        node.tpdo[1].enabled = True
        node.tpdo[1].save()

    node.tpdo.read()
    configure([cia402.STATUSWORD], 1)
    node.nmt.send_command(cia402.NMT_START)
    assert lengths_after(3) == [2, 2, 2]
    node.tpdo[1].enabled = False
    node.tpdo[1].save()
    assert lengths_after(3) == []
    configure([cia402.STATUSWORD, cia402.VELOCITY_ACTUAL], 2)
    assert lengths_after(4) == [6, 6]
    master.reset_communication(1)  # the dictionary's TPDO 1 again
    node.nmt.send_command(cia402.NMT_START)
    count = node.sdo[cia402.TPDO_MAPPING][0].raw
    mapped = [node.sdo[cia402.TPDO_MAPPING][sub].raw & 0xFF for sub in range(1, count + 1)]
    assert node.sdo[cia402.TPDO_PARAMETERS][2].raw == 1
    assert lengths_after(2) == [sum(mapped) // 8] * 2


def cruising_with_position_on_sync(drives: SimulatedDrives, master, model: str) -> tuple[canopen.RemoteNode, float]:
    """Node 1 sending 0x6064 alone in TxPDO 1 at every SYNC, enabled and cruising at 600 rpm:
    (its RemoteNode, its motor's increments a second)."""
    node = master.node(1, MODELS[model])
    node.tpdo.read()
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(cia402.POSITION_ACTUAL)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.tpdo.save()
    enable(node)
    node.sdo[cia402.TARGET_VELOCITY].raw = 600
    # Reading the positions steps the motors, whatever the drives' clock.
    assert wait_until(lambda: abs(drives.motor_velocities()[0] - 600) < 1, 2.0, action=drives.motor_positions)
    return node, 600 / 60 * drives.nodes[1].motor.encoder_counts_per_turn


def hold_syncs(drives: SimulatedDrives, seconds: float) -> None:
    """Every SYNC held ``seconds`` before the drives see it: a listener ahead of theirs on their
    bus's notifier (a busy machine's late thread)."""

    def hold(message) -> None:
        if message.arbitration_id == cia402.SYNC_COB_ID:
            time.sleep(seconds)

    drives.network.notifier.listeners.insert(0, hold)


def test_a_sync_samples_the_motor_as_it_is_at_the_sync(buses, master, drive_model):
    """A real EPOS4 samples its position when the SYNC comes. The simulation steps its motors on
    a clock thread and at every frame it receives: with that thread at 250 ms (a stalled or
    starved thread, or simply a slow clock), the TxPDO must still report the motor at the SYNC,
    not where the clock last left it (it once did: up to a clock period old)."""
    drive_bus, _ = buses
    drives = one_drive(drive_bus, drive_model, clock_period=0.25)
    try:
        node, counts_per_s = cruising_with_position_on_sync(drives, master, drive_model)
        for _ in range(5):
            sent = time.monotonic()
            master.network.sync.transmit()
            node.tpdo[1].wait_for_reception(1.0)
            reported = node.tpdo[1].map[0].raw  # 0x6064, the one object mapped
            now, read = drives.motor_positions()[0], time.monotonic()
            # Sampled between the SYNC's sending and this read (a frame within FRAME_STEP_S of
            # the last step does not step again): within the motion in between.
            earliest = sent - FRAME_STEP_S
            assert now - counts_per_s * (read - earliest) - 1 <= reported <= now + 1
    finally:
        drives.close()


def test_a_sync_handled_late_still_samples_the_motor_at_the_sync(buses, master, drive_model):
    """On the bus a SYNC is an instant; the drive samples its position there. The simulation
    hands a frame to its drives on a thread of this process, which a busy machine runs late:
    here a listener ahead of the drives' holds every SYNC 30 ms. The TxPDO must still report the
    motor as it was when the SYNC was sent (it once reported it 30 ms later: at 600 rpm about
    one fifth of a motor turn). The drives' clock is off here (10 s): a thread that steps the
    motors past a frame's instant before the frame is handled makes the frame act from that
    step, and the clock would do that in one hold of eight at 250 ms."""
    drive_bus, _ = buses
    drives = one_drive(drive_bus, drive_model, clock_period=10.0)
    held = 0.03
    try:
        node, counts_per_s = cruising_with_position_on_sync(drives, master, drive_model)
        hold_syncs(drives, held)
        for _ in range(3):
            before = time.monotonic()
            master.network.sync.transmit()
            after = time.monotonic()
            node.tpdo[1].wait_for_reception(1.0)
            reported = node.tpdo[1].map[0].raw  # 0x6064, the one object mapped
            reading = time.monotonic()
            now = drives.motor_positions()[0]  # the motor at an instant between reading and read
            read = time.monotonic()
            assert reading - after >= held  # the SYNC was handled late
            # The motor at the SYNC: between where it was just before sending it (less the
            # steps a burst of frames shares) and just after (at most and at least, whenever
            # between reading and read the position was taken: a slow guest takes milliseconds).
            at_before = now - counts_per_s * (read - before + FRAME_STEP_S)
            at_after = now - counts_per_s * (reading - after)
            assert at_before - 1 <= reported <= at_after + 1
    finally:
        drives.close()


@pytest.mark.parametrize("bus_spec", ["virtual"], indirect=True)  # SocketCAN's kernel stamps every frame itself
def test_a_sync_handled_late_is_answered_at_the_instant_of_its_sample(buses, master, drive_model):
    """A real drive answers a SYNC within a fraction of a millisecond, so on a real bus a TxPDO's
    timestamp is the instant of the position it reports, and the host times positions by their
    frames (drivers/velocity_check.py). The simulation samples the motor at the SYNC however
    late its thread handles it (the test above): its answer must carry that instant too. It
    once carried the late handling's: on a machine whose cores all the robots of ``omni-sim
    --scenario twenty`` saturate, positions 30-150 ms older than their frames made a steadily
    turning wheel's encoder seem three times slower than its speed, and the host quick-stopped
    the robot for a wrong velocity unit it did not have."""
    drive_bus, _ = buses
    drives = one_drive(drive_bus, drive_model, clock_period=10.0)  # no clock step past the SYNC (the test above)
    held = 0.03
    try:
        node, _ = cruising_with_position_on_sync(drives, master, drive_model)
        hold_syncs(drives, held)
        for _ in range(3):
            before = time.time()  # the SYNC's timestamp is taken between these (python-can's, at sending)
            master.network.sync.transmit()
            after = time.time()
            node.tpdo[1].wait_for_reception(1.0)
            answered = node.tpdo[1].timestamp  # the TxPDO's own frame timestamp
            assert time.time() - after >= held  # the SYNC was handled late
            # At the SYNC's instant, or the motors' last step just before it (FRAME_STEP_S).
            assert before - FRAME_STEP_S - 1e-3 <= answered <= after + 1e-3, (answered - before, after - before)
    finally:
        drives.close()


def test_how_the_time_is_cut_does_not_change_the_motion():
    """The motors are stepped by a clock thread, by every frame and by every read, so the gaps
    between steps are whatever those make them. Each step is the closed form of the motion (the
    demand's ramps, the motor's lag): twin drives, one stepped 4 ms at a time and one in a few
    long gaps cut at random, move alike through a ramp up, a reversal through zero (the
    deceleration down to zero, then the acceleration) and a steady cruise."""
    from drivers.sim.epos import SimulatedEpos, SimulatedNetwork

    twins = []
    for _ in range(2):
        twin = SimulatedEpos(SimulatedNetwork(None, lambda can_id: True), 1, MotorSettings(), np.random.default_rng(0))
        twin.state = State.OPERATION_ENABLED
        twins.append(twin)
    fine, coarse = twins
    rng = np.random.default_rng(4)
    now = 0.0
    for target, seconds in ((1000, 1.0), (-800, 1.5), (-800, 0.5)):
        for twin in twins:
            twin.node.set_data(cia402.TARGET_VELOCITY, 0, struct.pack("<i", target))
        for k in range(1, round(seconds / 0.004) + 1):
            fine.advance(0.004, now + k * 0.004)
        start = now
        for cut in [*np.sort(rng.uniform(0.0, seconds, 3)), seconds]:
            coarse.advance(now + cut - start, now + cut)
            start = now + cut
        now += seconds
        assert coarse.velocity_rpm == pytest.approx(fine.velocity_rpm, abs=1e-6)
        assert coarse.position == pytest.approx(fine.position, abs=1e-6 * abs(fine.position) + 1e-6)
    assert abs(fine.velocity_rpm + 800) < 1e-3  # steady at the last target
    before = fine.position
    fine.advance(0.5, now + 0.5)
    assert fine.position - before == pytest.approx(-800 / 60 * 2000 * 0.5, rel=1e-9)


def test_a_step_is_the_lagged_ramps_solution():
    """lagged_ramp against the motor's equation integrated in small steps: v' = (d - v) / τ,
    d ramping at σ, and the turn the integral of v."""
    from drivers.sim.cia402_drive import lagged_ramp

    for demand, slope, velocity, tau, dt in ((0.0, 5000.0, 0.0, 0.02, 0.05), (300.0, -8000.0, 450.0, 0.03, 0.1)):
        speed, turned = lagged_ramp(demand, slope, velocity, tau, dt)
        n = 200_000
        h = dt / n
        v, area = velocity, 0.0
        for k in range(n):  # RK2 on v' = (d(t) - v) / tau, the trapezoid for the turn
            d0, d1 = demand + slope * k * h, demand + slope * (k + 1) * h
            k1 = (d0 - v) / tau
            k2 = (d1 - (v + h * k1)) / tau
            v_next = v + 0.5 * h * (k1 + k2)
            area += 0.5 * (v + v_next) * h
            v = v_next
        assert speed == pytest.approx(v, rel=1e-7, abs=1e-7)
        assert turned == pytest.approx(area, rel=1e-7, abs=1e-7)


def test_a_reversal_decelerates_to_zero_then_accelerates():
    """0x6084 brings the demand down to zero, 0x6083 then up to the new target of the other
    sign (the profile generator of CiA 402), whatever the steps: at 20,000 and 10,000 rpm/s from
    1000 to -800 rpm, zero after 50 ms and the target after 130 ms."""
    from drivers.sim.epos import SimulatedEpos, SimulatedNetwork

    drive = SimulatedEpos(SimulatedNetwork(None, lambda can_id: True), 1, MotorSettings(), np.random.default_rng(0))
    drive.state = State.OPERATION_ENABLED
    drive.node.set_data(cia402.PROFILE_ACCELERATION, 0, struct.pack("<I", 10_000))
    drive.node.set_data(cia402.PROFILE_DECELERATION, 0, struct.pack("<I", 20_000))
    drive.node.set_data(cia402.TARGET_VELOCITY, 0, struct.pack("<i", 1000))
    drive.advance(1.0, 1.0)
    assert drive.demand_rpm == 1000.0
    drive.node.set_data(cia402.TARGET_VELOCITY, 0, struct.pack("<i", -800))
    drive.advance(0.03, 1.03)
    assert drive.demand_rpm == pytest.approx(1000 - 20_000 * 0.03)
    drive.advance(0.04, 1.07)  # through zero at 1.05 s
    assert drive.demand_rpm == pytest.approx(-10_000 * 0.02)
    drive.advance(0.1, 1.17)
    assert drive.demand_rpm == -800.0

"""Hardware-in-the-loop tests of the EPOS driver against the simulated drives.

They run on python-can's ``virtual`` interface (a fresh channel per test), and the same tests
run on SocketCAN ``vcan0`` when the machine has it (``ip link add vcan0 type vcan``); the
fixtures ``buses`` and ``rig`` are in ``conftest.py``. The hazards of real drives (a crash at
speed, a hung loop, a drive that leaves OPERATION ENABLED, ...) are in ``test_drive_safety.py``.
"""

from __future__ import annotations

import itertools
import time
import uuid

import can
import canopen
import numpy as np
import pytest
from can_helpers import (
    GEARING,
    RIG_TIMEOUTS,
    VCAN,
    drive_for,
    new_bank,
    new_drives,
    reaches,
    scaled,
    standstill,
    wait_until,
)

from drivers.can_bus import BusError, open_bus, open_logged_bus, parse_spec
from drivers.epos import EposBank
from drivers.epos_settings import DEFAULT_DCF, EposOptions, configuration
from drivers.kinematics import OmniKinematics, Wheel, integrate_body_velocity, paper_layout
from drivers.odometry import WheelOdometry
from drivers.sim import SimulatedDrives
from drivers.wheel_drives import DriveError


def test_start_enables_and_commanded_speeds_are_reached_within_the_ramp(rig):
    drives, bank = rig
    assert bank.read().enabled
    target = np.array([6.0, -4.0, 2.5])  # rad/s at the wheels
    # 100 rad/s² ramps 6 rad/s in 0.06 s; the motor lags 10 ms; 0.4 s is ample (times SLOWNESS:
    # in the emulated guest a fixed window once ended with a wheel still at 3 rpm).
    # Both the feedback and the motors themselves: the speed a TxPDO reports carries the drive's
    # measurement noise (1 rpm quantization and more), so it can read within 1 % of the target a
    # little before the motor is (seen: 680.2 rpm of 687.5 under the full suite's load).
    assert wait_until(
        lambda: (
            np.allclose(bank.read().speeds, target, rtol=0.01, atol=0.02)
            and np.allclose(drives.motor_velocities(), GEARING.motor_rpm(target), rtol=0.01)
        ),
        0.4,
        action=lambda: bank.set_wheel_speeds(target),
    )
    feedback = bank.read()
    np.testing.assert_allclose(feedback.speeds, target, rtol=0.01, atol=0.02)
    assert feedback.faults == ()
    np.testing.assert_allclose(drives.motor_velocities(), GEARING.motor_rpm(target), rtol=0.01)
    assert wait_until(
        lambda: np.allclose(bank.read().speeds, 0.0, atol=0.02), 0.3, action=lambda: bank.set_wheel_speeds(np.zeros(3))
    )


def stop_and_settle(drives, bank) -> None:
    """Command zero until the motors stand still and the drives' last position reports came in
    (a fixed wait was too short in the emulated guest beside another guest)."""

    def settled() -> bool:
        bank.set_wheel_speeds(np.zeros(3))
        return standstill(drives, 0.5) and np.allclose(
            bank.read().angles, GEARING.wheel_angles(drives.motor_positions()), atol=2e-3
        )

    assert wait_until(settled, 2.0), "the wheels did not settle after the zero command"


def test_wheel_angles_follow_the_motors(rig):
    drives, bank = rig
    drive_for(bank, [3.0, 3.0, 3.0], 0.5)
    stop_and_settle(drives, bank)
    angles = bank.read().angles
    true = GEARING.wheel_angles(drives.motor_positions())
    np.testing.assert_allclose(angles, true, atol=0.01)
    assert np.all(angles > 0.8)  # about 3 rad/s for most of 0.5 s


def test_overcurrent_emcy_stops_all_wheels_and_is_reported(rig):
    drives, bank = rig
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    drives.inject_overcurrent(2)
    assert wait_until(lambda: any(f.code == 0x2310 for f in bank.read().faults), 1.0)
    fault = next(f for f in bank.read().faults if f.code == 0x2310)
    assert fault.node_id == 2 and "EMCY 0x2310" in fault.message
    # Whatever is asked, the wheels stop and stay stopped (polled: the quick-stop ramp takes
    # longer than a fixed 0.3 s in the emulated guest).
    assert wait_until(
        lambda: np.allclose(drives.motor_velocities()[[0, 2]], 0.0, atol=1.0),
        1.0,
        action=lambda: bank.set_wheel_speeds([5.0, 5.0, 5.0]),
    ), drives.motor_velocities()
    drive_for(bank, [5.0, 5.0, 5.0], 0.3)
    velocities = drives.motor_velocities()
    np.testing.assert_allclose(velocities[[0, 2]], 0.0, atol=1.0)  # quick-stopped, held
    assert not drives.nodes[2].powered and velocities[1] < 573.0  # its power stage is off: it coasts


def test_fault_reset_recovers_and_a_persistent_fault_is_bounded(rig):
    drives, bank = rig
    drives.inject_overcurrent(1)
    assert wait_until(lambda: bank.read().faults != (), 1.0)
    assert bank.fault_reset()
    assert bank.read().faults == ()
    # Every wheel back at speed (polled: in the emulated guest at slowness 29 a fixed 0.3 s was
    # not enough for the third drive).
    assert wait_until(
        lambda: np.allclose(bank.read().speeds, 4.0, rtol=0.02), 0.5, action=lambda: bank.set_wheel_speeds([4.0] * 3)
    ), bank.read().speeds
    drives.inject_overcurrent(3, persistent=True)
    assert wait_until(lambda: bank.read().faults != (), 1.0)
    assert not bank.fault_reset()
    drives.clear_overcurrent(3)
    assert bank.fault_reset()


def test_a_silent_node_is_detected(rig):
    drives, bank = rig
    drive_for(bank, [2.0, 2.0, 2.0], 0.2)
    drives.silence(3)
    assert wait_until(
        lambda: any(f.kind in ("heartbeat", "feedback") and f.node_id == 3 for f in bank.read().faults),
        1.0,
        action=lambda: bank.set_wheel_speeds([2.0, 2.0, 2.0]),
    )

    # The other two stop however the loop goes on commanding them, within a bound scaled to this
    # computer (it was a fixed 0.3 s of driving, which the guest at slowness 10.6 did not fit in),
    # and stay stopped.
    def command() -> None:
        bank.read()
        bank.set_wheel_speeds([2.0, 2.0, 2.0])

    assert wait_until(lambda: bool(np.all(np.abs(drives.motor_velocities()[:2]) <= 1.0)), 0.3, action=command)
    drive_for(bank, [2.0, 2.0, 2.0], 0.1)
    np.testing.assert_allclose(drives.motor_velocities()[:2], 0.0, atol=1.0)


def test_every_configuration_write_exists_is_writable_and_fits_its_type():
    """Checked against maxon's EPOS4 object dictionary, for the defaults and for large limits."""
    od = canopen.import_od(str(DEFAULT_DCF), node_id=2)
    for options in ({}, {"max_wheel_speed": 400.0, "acceleration": 5000.0}):
        writes = configuration(EposOptions(**options))
        assert len(writes) > 20
        for index, subindex, value in writes:
            entry = od[index]
            variable = entry if isinstance(entry, canopen.objectdictionary.ODVariable) else entry[subindex]
            assert variable.writable, f"0x{index:04X}:{subindex:02X} {variable.name} is not writable"
            variable.encode_raw(value + (2 if index & 0xFE00 in (0x1400, 0x1800) and subindex == 1 else 0))
            if variable.max is not None:
                assert variable.min <= value <= variable.max


def test_a_drive_that_never_boots_is_named(buses):
    drive_bus, host_bus = buses
    drives = SimulatedDrives(drive_bus, node_ids=(1, 2)).start()
    bank = EposBank(host_bus, boot_timeout=0.3)
    try:
        with pytest.raises(DriveError, match=r"EPOS node 3 did not boot within 0\.3 s"):
            bank.start()
    finally:
        bank.close()
        drives.close()


def test_commands_before_start_are_refused():
    bus = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        with pytest.raises(DriveError, match="start"):
            EposBank(bus).set_wheel_speeds([0, 0, 0])
        with pytest.raises(ValueError, match=r"one drive per wheel: 3 wheels, got node ids \[1, 2\]"):
            EposBank(bus, node_ids=(1, 2))
    finally:
        bus.shutdown()


def test_odometry_from_the_drives_matches_the_commanded_motion(rig):
    drives, bank = rig
    kinematics = paper_layout(30.0, 0.185, 0.04)
    odometry = WheelOdometry(kinematics)
    odometry.update(bank.read().angles)
    body = np.array([0.3, 0.1, 0.5])  # u, v, ω
    started = time.monotonic()
    drive_for(bank, kinematics.wheel_speeds(*body), 1.0)
    stop_and_settle(drives, bank)
    moving_s = time.monotonic() - started  # the longest the wheels can have turned
    step = odometry.update(bank.read().angles)
    true_turned = GEARING.wheel_angles(drives.motor_positions())
    expected = WheelOdometry(kinematics)
    expected.update(np.zeros(3))
    np.testing.assert_allclose(step.pose, expected.update(true_turned).pose, atol=0.01)
    # The scale, which the check above shares with the drives: 1 s at 0.5 rad/s, less the ramp
    # up, and no more than 0.5 rad/s for as long as the wheels can have turned (in the emulated
    # guest the zero command takes a while to arrive: 0.67 rad there once, beside another worker).
    assert 0.75 * 0.5 <= step.pose[2] <= 0.5 * moving_s


def test_odometry_in_floats_is_eq_7_inverted_by_numpy_on_three_and_on_five_wheels():
    """The loop's odometry maps the wheel turns in plain Python floats: the same displacement
    as eq. 7's numpy inverse, to rounding, and on five wheels the same slip."""
    five = OmniKinematics(tuple(Wheel(72.0 * k, 0.2, 72.0 * k + 90.0, 0.05) for k in range(5)))
    rng = np.random.default_rng(7)
    for kinematics in (paper_layout(30.0, 0.185, 0.04), five):
        odometry = WheelOdometry(kinematics, pose=(0.5, -0.2, 0.4))
        angles = rng.uniform(-10.0, 10.0, kinematics.count)
        odometry.update(angles)
        for _ in range(20):
            turned = rng.uniform(-0.3, 0.3, kinematics.count)
            angles = angles + turned
            before = odometry.pose
            step = odometry.update(angles)
            fit = kinematics.fit(turned)
            expected = integrate_body_velocity((0.0, 0.0, 0.0), *fit.body, 1.0)
            np.testing.assert_allclose(step.displacement, expected, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(step.pose, integrate_body_velocity(before, *fit.body, 1.0), atol=1e-12)
            assert step.slip == pytest.approx(fit.residual, rel=1e-9, abs=1e-15)
    with pytest.raises(ValueError, match="expected 3 wheel angles"):
        WheelOdometry(paper_layout(30.0, 0.185, 0.04)).update([0.0, 1.0])


def test_odometry_is_exact_for_constant_body_velocity():
    kinematics = paper_layout(30.0, 0.185, 0.04)
    odometry = WheelOdometry(kinematics, pose=(1.0, 2.0, 0.3))
    odometry.update(np.zeros(3))
    # Pure rotation: every wheel turns by L_w Δθ / r.
    angle = 0.185 * 1.0 / 0.04
    step = odometry.update(np.full(3, angle))
    assert step.pose == pytest.approx((1.0, 2.0, 1.3))
    np.testing.assert_allclose(step.displacement, [0.0, 0.0, 1.0], atol=1e-12)
    # Many small steps of a constant twist end where one big step does.
    body = np.array([0.4, -0.1, 0.7])
    small = WheelOdometry(kinematics)
    small.update(np.zeros(3))
    for k in range(1, 101):
        small.update(kinematics.wheel_matrix @ body * k * 0.01)
    big = WheelOdometry(kinematics)
    big.update(np.zeros(3))
    np.testing.assert_allclose(big.update(kinematics.wheel_matrix @ body).pose, small.pose, atol=1e-12)


def test_bus_specs():
    assert parse_spec("socketcan:can0") == ("socketcan", "can0")
    for bad in ("can0", "serial:ttyUSB0", "virtual:"):
        with pytest.raises(BusError):
            parse_spec(bad)
    if not VCAN:
        # The real SocketCAN path, as far as this machine allows: a one-line error, no traceback.
        with pytest.raises(BusError, match="socketcan:vcan0: cannot open"):
            open_bus("socketcan:vcan0")


def test_a_virtual_bus_gives_each_receiver_its_own_frame_as_python_can_does():
    """open_bus's virtual bus copies without deepcopy: each receiver's frame has its own data
    (the sender may reuse its buffer), the sending bus's channel, a fresh timestamp and is_rx; a
    plain python-can virtual bus on the same channel exchanges frames with it both ways."""
    channel = uuid.uuid4().hex
    ours, other, third = open_bus(f"virtual:{channel}"), open_bus(f"virtual:{channel}"), None
    try:
        third = can.Bus(interface="virtual", channel=channel)
        frame = can.Message(arbitration_id=0x181, data=bytearray(b"\x01\x02\x03"), is_extended_id=False)
        before = time.time()
        ours.send(frame)
        frame.data[0] = 0xFF  # the sender reuses its buffer at once
        received = [bus.recv(timeout=1.0) for bus in (other, third)]
        for message in received:
            assert message is not None and message is not frame
            assert bytes(message.data) == b"\x01\x02\x03" and message.arbitration_id == 0x181
            assert message.is_rx and message.channel == channel and message.timestamp >= before
        assert received[0].data is not received[1].data
        assert ours.recv(timeout=0.05) is None  # not its own frames (receive_own_messages off)
        third.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False))
        back = ours.recv(timeout=1.0)
        assert back is not None and back.arbitration_id == 0x701 and bytes(back.data) == b"\x05"
    finally:
        for bus in (ours, other, third):
            if bus is not None:
                bus.shutdown()


def test_traffic_can_be_recorded_in_a_candump_log(tmp_path):
    channel = uuid.uuid4().hex
    log_file = tmp_path / "traffic.log"
    peer = open_bus(f"virtual:{channel}")
    bus = open_logged_bus(f"virtual:{channel}", log_file)
    try:
        bus.send(can.Message(arbitration_id=0x201, data=b"\x0f\x00\x10\x00\x00\x00", is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x181, data=b"\x27\x02", is_extended_id=False))
        assert bus.recv(1.0) is not None
    finally:
        bus.shutdown()
        peer.shutdown()
    frames = list(can.LogReader(str(log_file)))
    assert [frame.arbitration_id for frame in frames] == [0x201, 0x181]
    assert log_file.read_text().split()[2].startswith("201#")  # candump -L format


class FlakyBus(can.BusABC):
    """A bus whose sending can be broken on purpose (a stand-in for bus-off)."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.broken = False
        super().__init__(channel=inner.channel_info)

    def send(self, msg, timeout=None):
        if self.broken:
            raise can.CanOperationError("bus-off (injected)")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


# The host heartbeat's sending thread dies on the broken bus, as it would on a real bus-off.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_bus_error_stops_the_wheels_and_recover_reopens_with_backoff():
    channel = f"virtual:{uuid.uuid4().hex}"
    drive_bus = open_bus(channel)
    drives = SimulatedDrives(drive_bus).start()
    flaky = FlakyBus(open_bus(channel))
    bank = EposBank(flaky, gearing=GEARING)
    replacement = []
    try:
        bank.start()
        drive_for(bank, [4.0, 4.0, 4.0], 0.2)
        flaky.broken = True
        bank.set_wheel_speeds([4.0, 4.0, 4.0])
        assert any(f.kind == "bus" and "bus-off" in f.message for f in bank.read().faults)
        # The drives stop by themselves once the host's heartbeat (on the broken bus) is gone.
        assert wait_until(lambda: np.all(np.abs(drives.motor_velocities()) < 1.0), 1.5)
        # The interface is down once, then opens every time: a start that fails on the reopened
        # bus (a stall of this machine past the drives' 250 ms watch on the host's heartbeat,
        # seen in CI) is what the next attempt is for, and no attempt finds the test out of buses.
        openings = itertools.chain([OSError("interface still down")], itertools.repeat(None))

        def reopen():
            failure = next(openings)
            if failure is not None:
                raise failure
            bus = open_bus(channel)
            replacement.append(bus)
            return bus

        assert bank.recover(reopen, first_delay=0.01)
        assert bank.read().faults == ()
        assert reaches(bank, [3.0] * 3), bank.read().speeds
    finally:
        bank.close()
        drives.close()
        for bus in (drive_bus, flaky, *replacement):
            bus.shutdown()


def test_dropped_frames_and_encoder_noise_do_not_raise_false_faults(rig):
    drives, bank = rig
    for node_id in (1, 2, 3):
        drives.drop_frames(node_id, 0.2)
        drives.set_encoder_noise(node_id, 2.0)
    drive_for(bank, [5.0, -5.0, 5.0], scaled(0.5))  # the same work on every computer (the guest)
    assert reaches(bank, [5.0, -5.0, 5.0]), bank.read().speeds
    assert bank.read().faults == ()
    for node_id in (1, 2, 3):  # healed before the rig closes: close() through 20 % lost answers is
        drives.drop_frames(node_id, 0.0)  # SDO retries, 15-50 s in the guest, and not what this tests


def test_the_sync_can_be_sent_after_the_setpoints(rig, monkeypatch):
    """The agent sends the SYNC after its cycle's work: set_wheel_speeds(sync=False) sends the
    RxPDOs (which act on arrival) and the host heartbeat but no SYNC, and sync() sends it; the
    default sends both, as before."""
    _, bank = rig
    sent: list[int] = []
    real = bank.network.send_message
    monkeypatch.setattr(bank.network, "send_message", lambda can_id, data: (sent.append(can_id), real(can_id, data)))
    bank.set_wheel_speeds(np.array([1.0, 0.0, -1.0]), sync=False)
    assert sorted(sent[:3]) == [0x201, 0x202, 0x203] and 0x080 not in sent
    bank.sync()
    assert sent[-1] == 0x080
    sent.clear()
    bank.set_wheel_speeds(np.zeros(3))
    assert 0x080 in sent and sent.index(0x080) > max(sent.index(i) for i in (0x201, 0x202, 0x203))


def test_the_supply_voltage_is_read_from_the_drives_and_sags_with_load(epos_rig):
    """The EPOS4's 0x2200:01 (a generic drive without 0x6079 says nothing: the next test)."""
    drives, bank = epos_rig
    at_rest = bank.supply_voltage()
    assert at_rest is not None and 23.9 <= at_rest <= 24.0  # 24 V behind 0.2 Ω at the idle 0.2 A
    target = np.array([30.0, 30.0, 30.0])  # rad/s: 3440 rpm per motor at the rig's gearing
    assert wait_until(
        lambda: np.allclose(drives.motor_velocities(), GEARING.motor_rpm(target), rtol=0.01),
        1.0,
        action=lambda: bank.set_wheel_speeds(target),
    )
    loaded = bank.supply_voltage()
    assert loaded is not None and loaded < at_rest - 1.0
    drives.set_supply(19.0)  # a flat pack
    flat = bank.supply_voltage()
    assert flat is not None and flat < 19.0
    bank.set_wheel_speeds(np.zeros(3))


def test_a_supply_reading_in_another_unit_is_refused_not_taken(epos_rig):
    """0x2200:01 is read in 0.1 V; a drive that reported mV would read 240 V for a 24 V supply:
    above the EPOS4's highest overvoltage limit (58 V) it is no reading at all."""
    drives, bank = epos_rig
    for node in drives.nodes.values():
        node._supply_voltage = lambda: 2400.0  # 24 000 in 0.1 V units: what 24 V in mV would look like
    assert bank.supply_voltage() is None


def test_a_generic_drive_without_a_supply_object_reports_no_voltage(buses):
    """The generic drive's EDS has no 0x6079 DC link voltage: the supply is unknown (None, which
    the supply watch reports as such), never a number made up from another object."""
    drive_bus, host_bus = buses
    drives = new_drives("cia402", drive_bus).start()
    bank = new_bank("cia402", host_bus, gearing=GEARING, **RIG_TIMEOUTS)
    try:
        bank.start()
        assert bank.supply_voltage() is None
    finally:
        bank.close()
        drives.close()

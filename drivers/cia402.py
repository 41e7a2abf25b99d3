"""CANopen constants and the CiA 402 drive state machine, shared by the driver and the simulation.

Object indices, COB-ID bases, NMT commands, controlword commands and statusword states are
named here once; nothing else in ``drivers/`` writes a magic number. The state machine is CiA
402 section 6.3 as the Maxon EPOS4 firmware implements it (EPOS4 Firmware Specification,
"Device Control").
"""

from __future__ import annotations

import enum
import functools

# -- COB-ID bases (CiA 301 predefined connection set) ------------------------------------------
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TIME_COB_ID = 0x100
TPDO_BASES = (0x180, 0x280, 0x380, 0x480)
RPDO_BASES = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580
SDO_RX_BASE = 0x600
HEARTBEAT_BASE = 0x700
PDO_DISABLED = 0x8000_0000  # bit 31 of a PDO COB-ID: the PDO does not exist
PDO_NO_RTR = 0x4000_0000  # bit 30 of a TxPDO COB-ID: no remote request (as maxon's DCF has it)

# -- NMT (CiA 301) -----------------------------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
NMT_STATE_BOOTUP = 0x00
NMT_STATE_STOPPED = 0x04
NMT_STATE_OPERATIONAL = 0x05
NMT_STATE_PRE_OPERATIONAL = 0x7F

# -- object dictionary indices ---------------------------------------------------------------
ERROR_REGISTER = 0x1001
ERROR_BEHAVIOUR = 0x1029  # :01 on a communication error: 0 pre-operational, 1 no change, 2 stopped
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
IDENTITY = 0x1018
AXIS_CONFIGURATION = 0x3000  # EPOS4 :05 main sensor resolution [inc/turn], :06 max system speed [rpm]
POWER_SUPPLY = 0x2200  # EPOS4 :01 power supply voltage, UNSIGNED16, ro, not PDO-mappable (SUPPLY_VOLTAGE_UNIT_V)
# The unit of 0x2200:01. maxon's DCF gives none; its firmware specification gives 0.1 V, which
# this machine cannot confirm: the driver takes 0.1 V and refuses, as implausible, a reading above
# the highest overvoltage limit the DCF allows (0x2201:02 HighLimit 58000 mV), which a drive that
# reported in mV would give at any supply above 5.8 V.
SUPPLY_VOLTAGE_UNIT_V = 0.1
MAX_SUPPLY_V = 58.0
GEAR_CONFIGURATION = 0x3003  # EPOS4 :01 reduction numerator, :02 denominator
ENCODER_1 = 0x3010  # EPOS4 digital incremental encoder 1, :01 number of pulses
RPDO_PARAMETERS = 0x1400
RPDO_MAPPING = 0x1600
TPDO_PARAMETERS = 0x1800
TPDO_MAPPING = 0x1A00
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
FAULT_REACTION_OPTION = 0x605E
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
DC_LINK_VOLTAGE = 0x6079  # DC link circuit voltage [mV], UNSIGNED32 (CiA 402)
MAX_PROFILE_VELOCITY = 0x607F
MAX_MOTOR_SPEED = 0x6080  # [rpm] (CiA 402: in rpm whatever the velocity unit)
PROFILE_ACCELERATION = 0x6083
PROFILE_DECELERATION = 0x6084
QUICK_STOP_DECELERATION = 0x6085
POSITION_ENCODER_RESOLUTION = 0x608F  # :01 encoder increments per :02 motor revolutions
SI_UNIT_VELOCITY = 0x60A9
MAX_ACCELERATION = 0x60C5
TARGET_VELOCITY = 0x60FF

# -- velocity units a drive may count 0x60FF, 0x606C and 0x607F in (the robot file names one) --
VELOCITY_UNITS = {
    "rpm": "motor revolutions per minute (0x60A9 = 0x00B44700)",
    "increments_per_s": "encoder increments per second at the motor",
}

# -- modes of operation (0x6060) ---------------------------------------------------------------
PROFILE_VELOCITY_MODE = 3

# -- controlword commands (0x6040) -------------------------------------------------------------
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  # acts on its rising edge
CW_HALT = 0x0100

# -- options ---------------------------------------------------------------------------------
QUICK_STOP_AND_HOLD = 6  # 0x605A: quick-stop ramp, then stay in QUICK STOP ACTIVE (maxon's default)
ABORT_CONNECTION_QUICK_STOP = 3  # 0x6007: quick stop on a lost connection (heartbeat)
COMMUNICATION_ERROR_PRE_OPERATIONAL = 0  # 0x1029:01: NMT pre-operational on a communication error
RPM_UNIT = 0x00B44700  # 0x60A9 for rpm (CiA 402 SI unit: prefix 10^0, unit min⁻¹)


class State(enum.Enum):
    """CiA 402 drive states, with the statusword bits (mask, value) that identify them."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def statusword_bits(self) -> int:
        return self.value[1]


@functools.lru_cache(maxsize=256)
def state_of(statusword: int) -> State:
    """The CiA 402 state a statusword reports (memoized: the loop asks for every drive, twice a
    cycle, and a drive's statusword rarely changes)."""
    for state in State:
        mask, value = state.value
        if statusword & mask == value:
            return state
    return State.NOT_READY_TO_SWITCH_ON


SW_VOLTAGE_ENABLED = 0x0010
SW_WARNING = 0x0080
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400


def next_state(state: State, controlword: int, previous_controlword: int) -> State:
    """The state after the drive receives ``controlword`` (CiA 402 transitions 2-12, 15)."""
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
        rising = controlword & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET
        return State.SWITCH_ON_DISABLED if state is State.FAULT and rising else state
    command = controlword & 0x8F
    if not controlword & 0x02:  # disable voltage: bit 1 clear
        return State.SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop: bit 2 clear (bit 1 set)
        if state is State.OPERATION_ENABLED:
            return State.QUICK_STOP_ACTIVE
        if state is State.QUICK_STOP_ACTIVE:
            return state
        return State.SWITCH_ON_DISABLED
    if command & 0x0F == CW_SHUTDOWN:
        if state in (State.SWITCH_ON_DISABLED, State.SWITCHED_ON, State.OPERATION_ENABLED):
            return State.READY_TO_SWITCH_ON
    elif command & 0x0F == CW_SWITCH_ON:
        if state in (State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED):
            return State.SWITCHED_ON
    elif command & 0x0F == CW_ENABLE_OPERATION:
        if state in (State.SWITCHED_ON, State.QUICK_STOP_ACTIVE):
            return State.OPERATION_ENABLED
        if state is State.READY_TO_SWITCH_ON:
            return State.SWITCHED_ON  # the EPOS4 passes through "switched on"
    return state

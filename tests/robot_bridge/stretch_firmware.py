"""The hardware under stretch_body, emulated: the boards behind the serial ports and the Dynamixel servos.

Only what sits *below* stretch_body's own classes is fake here. stretch_body's Transport,
its COBBS framing and CRC, its RPC packing and unpacking, Stepper, Pimu, Wacc, Base, Lift,
Arm, DynamixelXL430, StretchGripper and Robot all run unchanged on top of:

- ``SerialPort``: stands in for ``aioserial.AioSerial`` (a USB serial device); it speaks the
  transport's V0 and V1 frame protocols (framed by ``firmware_framing``, the boards' own COBS and
  CRC) and hands each RPC to the board on that port;
- ``StepperBoard`` / ``PimuBoard`` / ``WaccBoard``: firmware that answers stretch_body's RPCs
  (board info, status in protocol p1 layout, commands, triggers, motion limits) and moves
  the motor with a trapezoidal profile in simulated time;
- ``DxlPortHandler`` / ``DxlPacketHandler`` / ``DxlGroupSyncRead``: the Dynamixel SDK's port and
  packet layer over a control table per servo id, with goal/profile/moving/load registers.

Time is ``Hardware.advance(dt_s)``: nothing moves unless a test advances it, so a 2 m drive
at 0.12 m/s takes 17 s of simulated time and no wall time.
"""

from __future__ import annotations

import math
import struct
import tempfile
from dataclasses import dataclass, field
from typing import Any

import serial
from stretch_body import transport as tp

from tests.robot_bridge import firmware_framing as framing

PULL_FIRST, PULL_MORE = tp.RPC_V1_PULL_FRAME_FIRST, tp.RPC_V1_PULL_FRAME_MORE
PUSH_ONLY, PUSH_FIRST_MORE = tp.RPC_V1_PUSH_FRAME_FIRST_ONLY, tp.RPC_V1_PUSH_FRAME_FIRST_MORE
PUSH_MORE, PUSH_LAST = tp.RPC_V1_PUSH_FRAME_MORE, tp.RPC_V1_PUSH_FRAME_LAST


def _board_info(variant: str, firmware: str) -> bytes:
    return variant.encode().ljust(20, b"\0") + firmware.encode().ljust(20, b"\0")


# -- steppers ------------------------------------------------------------------------------

MODE_SAFETY, MODE_FREEWHEEL, MODE_HOLD, MODE_POS_PID, MODE_VEL_PID = 0, 1, 2, 3, 4
MODE_POS_TRAJ, MODE_VEL_TRAJ, MODE_CURRENT, MODE_POS_TRAJ_INCR = 5, 6, 7, 8
DIAG_POS_CALIBRATED, DIAG_RUNSTOP_ON, DIAG_NEAR_POS_SETPOINT, DIAG_NEAR_VEL_SETPOINT = 1, 2, 4, 8
DIAG_IS_MOVING, DIAG_IS_MG_MOVING, DIAG_IN_GUARDED_EVENT = 16, 128, 512
TRIGGER_MARK_POS, TRIGGER_POS_CALIBRATED, TRIGGER_RESET_POS_CALIBRATED = 1, 32, 16
NEAR_SETPOINT_RAD = 0.05


@dataclass
class StepperBoard:
    """A hello-motor board: position (motor rad), trapezoidal motion generator, flags in ``diag``."""

    hardware: Hardware
    calibrated: bool = True
    pos_rad: float = 0.0
    stuck: bool = False
    """The motor does not move (powered off, jammed): commands are taken and nothing happens."""
    contact_at_rad: float | None = None
    """An obstacle: moving past it stops the motor there with a guarded (contact) event."""
    vel_rad_s: float = 0.0
    mode: int = MODE_SAFETY
    target_rad: float | None = None
    vel_target_rad_s: float = 0.0
    v_max: float = 1.0
    a_max: float = 1.0
    limits: tuple[float, float] = (-math.inf, math.inf)
    incr_trigger: int = -1
    guarded: bool = False
    commands: list[dict[str, float]] = field(default_factory=list)

    def rpc(self, data: bytes) -> bytes:
        rpc_id, body = data[0], data[1:]
        if rpc_id == 17:  # RPC_GET_STEPPER_BOARD_INFO
            return bytes([18]) + _board_info("Stepper.1", "Stepper.v0.4.0p1")
        if rpc_id == 3:  # RPC_GET_STATUS
            return bytes([4]) + self._status()
        if rpc_id == 1:  # RPC_SET_COMMAND
            self._command(body)
        elif rpc_id == 9:  # RPC_SET_TRIGGER
            trigger, value = struct.unpack_from("<If", body)
            if trigger & TRIGGER_MARK_POS:
                self.pos_rad = value
            if trigger & TRIGGER_POS_CALIBRATED:
                self.calibrated = True
            if trigger & TRIGGER_RESET_POS_CALIBRATED:
                self.calibrated = False
        elif rpc_id == 19:  # RPC_SET_MOTION_LIMITS
            self.limits = struct.unpack_from("<ff", body)
        return bytes([rpc_id + 1])

    def _command(self, body: bytes) -> None:
        mode, x_des, v_des, a_des, stiffness, i_ff, i_pos, i_neg, incr = struct.unpack_from("<Bfffffff B", body)
        self.commands.append({"mode": mode, "x_des": x_des, "v_des": v_des, "a_des": a_des})
        self.mode = mode
        self.v_max, self.a_max = abs(v_des) or 1e-9, abs(a_des) or 1e-9
        if self.hardware.runstop or self.stuck:
            return
        if mode == MODE_POS_TRAJ:
            self.target_rad = x_des
        elif mode == MODE_POS_TRAJ_INCR and incr != self.incr_trigger:
            self.incr_trigger = incr
            self.target_rad = (self.target_rad if self.target_rad is not None else self.pos_rad) + x_des
        elif mode in (MODE_VEL_TRAJ, MODE_VEL_PID):
            self.target_rad, self.vel_target_rad_s = None, v_des
        elif mode in (MODE_SAFETY, MODE_FREEWHEEL, MODE_HOLD):
            self.target_rad, self.vel_target_rad_s = None, 0.0
        if self.target_rad is not None:
            self.target_rad = min(max(self.target_rad, self.limits[0]), self.limits[1])
            self.guarded = False

    def advance(self, dt_s: float) -> None:
        if self.hardware.runstop:
            self.vel_rad_s, self.target_rad = 0.0, None
            return
        if self.target_rad is not None:
            error = self.target_rad - self.pos_rad
            speed = min(self.v_max, math.sqrt(2.0 * self.a_max * abs(error)))
            want = math.copysign(speed, error)
        else:
            want = self.vel_target_rad_s
        step = self.a_max * dt_s
        self.vel_rad_s += max(-step, min(step, want - self.vel_rad_s))
        new = self.pos_rad + self.vel_rad_s * dt_s
        if self.target_rad is not None and (self.target_rad - self.pos_rad) * (self.target_rad - new) <= 0:
            new, self.vel_rad_s = self.target_rad, 0.0  # arrived (the profile would overshoot by a tick)
        if self.contact_at_rad is not None and (self.pos_rad - self.contact_at_rad) * (new - self.contact_at_rad) <= 0 \
                and new != self.pos_rad:
            new, self.vel_rad_s, self.target_rad, self.guarded = self.contact_at_rad, 0.0, None, True
        self.pos_rad = new

    def _status(self) -> bytes:
        diag = 0
        if self.calibrated:
            diag |= DIAG_POS_CALIBRATED
        if self.hardware.runstop:
            diag |= DIAG_RUNSTOP_ON
        if self.target_rad is not None and abs(self.target_rad - self.pos_rad) < NEAR_SETPOINT_RAD:
            diag |= DIAG_NEAR_POS_SETPOINT
        if abs(self.vel_rad_s) > 1e-6:
            diag |= DIAG_IS_MOVING | DIAG_IS_MG_MOVING
        elif self.target_rad is not None and abs(self.target_rad - self.pos_rad) > 1e-9:
            diag |= DIAG_IS_MG_MOVING  # the profile is about to start
        if self.guarded:
            diag |= DIAG_IN_GUARDED_EVENT
        # p1: mode, effort_ticks, pos (double), vel, err, diag, timestamp (us, u64), debug, guarded,
        # waypoint setpoint, segment id
        return struct.pack("<Bfdff IQ fI fH", self.mode, 0.0, self.pos_rad, self.vel_rad_s, 0.0, diag,
                           self.hardware.now_us, 0.0, int(self.guarded), 0.0, 0)


# -- pimu, wacc ------------------------------------------------------------------------------

STATE_RUNSTOP_EVENT, STATE_LOW_VOLTAGE_ALERT = 16, 256
TRIGGER_RUNSTOP_RESET, TRIGGER_RUNSTOP_ON = 2, 256


@dataclass
class PimuBoard:
    """Power and IMU board: battery voltage, the runstop button and its reset, motor sync."""

    hardware: Hardware
    voltage_v: float = 12.4

    def rpc(self, data: bytes) -> bytes:
        rpc_id, body = data[0], data[1:]
        if rpc_id == 7:  # RPC_GET_PIMU_BOARD_INFO
            return bytes([8]) + _board_info("Pimu.1", "Pimu.v0.4.0p1")
        if rpc_id == 3:  # RPC_GET_PIMU_STATUS
            return bytes([4]) + self._status()
        if rpc_id == 5:  # RPC_SET_PIMU_TRIGGER
            (trigger,) = struct.unpack_from("<I", body)
            if trigger & TRIGGER_RUNSTOP_RESET:
                self.hardware.runstop = False
            if trigger & TRIGGER_RUNSTOP_ON:
                self.hardware.runstop = True
            return bytes([6]) + struct.pack("<I", trigger)
        return bytes([rpc_id + 1])

    def _status(self) -> bytes:
        imu = struct.pack("<17f", 0, 0, 9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0)
        state = (STATE_RUNSTOP_EVENT if self.hardware.runstop else 0) | (
            STATE_LOW_VOLTAGE_ALERT if self.voltage_v < 10.5 else 0)
        raw_voltage = self.voltage_v * 1024 / 20.0
        return imu + struct.pack("<fff4fIQHf", raw_voltage, 100.0, 300.0, 0, 0, 0, 0, state,
                                 self.hardware.now_us, 0, 0.0)


@dataclass
class WaccBoard:
    """Wrist accelerometer board: answers, nothing to move."""

    hardware: Hardware

    def rpc(self, data: bytes) -> bytes:
        rpc_id = data[0]
        if rpc_id == 7:  # RPC_GET_WACC_BOARD_INFO
            return bytes([8]) + _board_info("Wacc.1", "Wacc.v0.4.0p1")
        if rpc_id == 3:  # RPC_GET_WACC_STATUS
            return bytes([4]) + struct.pack("<fffhBBBBIIQI", 0, 0, 9.8, 0, 0, 0, 0, 0, 0, 0,
                                            self.hardware.now_us, 0)
        return bytes([rpc_id + 1])


class SerialPort:
    """A USB serial device as ``aioserial.AioSerial``: frames in, frames out, one board behind it."""

    def __init__(self, port: str, **_kwargs: Any) -> None:
        hardware = Hardware.current
        if hardware is None or port not in hardware.boards:
            raise serial.SerialException(2, f"could not open port {port}: [Errno 2] No such file or directory")
        self.board = hardware.boards[port]
        self._lock_file = tempfile.TemporaryFile()  # transport flock()s the port's descriptor
        self._out = bytearray()
        self._rx = bytearray()
        self._reply = b""
        self._push = bytearray()
        self.is_open = True

    def isOpen(self) -> bool:  # noqa: N802 - pyserial's name
        return self.is_open

    def fileno(self) -> int:
        return self._lock_file.fileno()

    def close(self) -> None:
        self.is_open = False
        self._lock_file.close()

    def reset_input_buffer(self) -> None:
        self._out.clear()

    def reset_output_buffer(self) -> None:
        self._rx.clear()

    def inWaiting(self) -> int:  # noqa: N802 - pyserial's name
        return len(self._out)

    def read(self, n: int = 1) -> bytes:
        data, self._out[:] = bytes(self._out[:n]), self._out[n:]
        return data

    def write(self, data: bytes) -> int:
        self._rx += data
        while 0 in self._rx:
            end = self._rx.index(0)
            frame, self._rx[:] = self._rx[:end], self._rx[end + 1:]
            self._frame(framing.unframe(bytes(frame)))  # raises on a bad CRC from stretch_body's transport
        return len(data)

    def _frame(self, frame: bytes) -> None:
        kind, data = frame[0], frame[1:]
        if kind == PULL_FIRST:
            self._reply = self.board.rpc(data)
        if kind in (PULL_FIRST, PULL_MORE):
            size = tp.RPC_V1_FRAME_DATA_MAX_BYTES
            chunk, self._reply = self._reply[:size], self._reply[size:]
            ack = tp.RPC_V1_PULL_FRAME_ACK_MORE if self._reply else tp.RPC_V1_PULL_FRAME_ACK_LAST
            self._send(bytes([ack]) + chunk)
        elif kind in (PUSH_ONLY, PUSH_FIRST_MORE, PUSH_MORE, PUSH_LAST):
            if kind in (PUSH_ONLY, PUSH_FIRST_MORE):
                self._push.clear()
            self._push += data
            reply = self.board.rpc(bytes(self._push)) if kind in (PUSH_ONLY, PUSH_LAST) else b""
            self._send(bytes([tp.RPC_V1_PUSH_ACK]) + reply)
        elif kind == tp.RPC_V0_START_NEW_RPC:  # the V0 protocol stretch_body speaks until it knows the firmware
            self._push.clear()
            self._send(bytes([tp.RPC_V0_ACK_NEW_RPC]))
        elif kind in (tp.RPC_V0_SEND_BLOCK_MORE, tp.RPC_V0_SEND_BLOCK_LAST):
            self._push += data
            if kind == tp.RPC_V0_SEND_BLOCK_LAST:
                self._reply = self.board.rpc(bytes(self._push))
                self._send(bytes([tp.RPC_V0_ACK_SEND_BLOCK_LAST]))
            else:
                self._send(bytes([tp.RPC_V0_ACK_SEND_BLOCK_MORE]))
        elif kind == tp.RPC_V0_GET_BLOCK:
            chunk, self._reply = self._reply[:tp.RPC_V0_BLOCK_SIZE], self._reply[tp.RPC_V0_BLOCK_SIZE:]
            ack = tp.RPC_V0_ACK_GET_BLOCK_MORE if self._reply else tp.RPC_V0_ACK_GET_BLOCK_LAST
            self._send(bytes([ack]) + chunk)
        else:
            raise AssertionError(f"unexpected transport frame {kind}")

    def _send(self, payload: bytes) -> None:
        self._out += framing.frame(payload)


# -- dynamixel ------------------------------------------------------------------------------

ADDR_TORQUE_ENABLE, ADDR_GOAL_POSITION, ADDR_PROFILE_VELOCITY = 64, 116, 112
ADDR_MOVING, ADDR_MOVING_STATUS, ADDR_PRESENT_LOAD, ADDR_PRESENT_VELOCITY = 122, 123, 126, 128
ADDR_PRESENT_POSITION, ADDR_HELLO_CALIBRATED, ADDR_MODEL_NUMBER = 132, 661, 0
XM430_IDS = {15: 1020, 16: 1020}
"""The DW3 wrist's pitch and roll are XM430-W350 servos (pitch runs in position-current mode)."""
TICKS_PER_S_PER_VEL_UNIT = 0.229 / 60.0 * 4096.0
"""Profile/present velocity registers count 0.229 rev/min."""


@dataclass
class Servo:
    """One Dynamixel X servo: a control table and a position that follows the goal at the profile velocity."""

    dxl_id: int
    hardware: Hardware
    calibrated: bool = True
    stuck: bool = False
    """Ignores goal positions (unpowered, runstopped, jammed)."""
    blocked_at_ticks: float | None = None
    """Something between the fingers: closing past this tick stops here with a load."""
    registers: dict[int, int] = field(default_factory=dict)
    pos_ticks: float = 2048.0
    vel_ticks_s: float = 0.0
    goals: list[int] = field(default_factory=list)
    _side: float = 1.0

    def read(self, addr: int) -> int:
        if addr == ADDR_MODEL_NUMBER:
            return XM430_IDS.get(self.dxl_id, 1060)  # else XL430-W250
        if addr == ADDR_HELLO_CALIBRATED:
            return int(self.calibrated)
        if addr == ADDR_PRESENT_POSITION:
            return int(round(self.pos_ticks))
        if addr == ADDR_PRESENT_VELOCITY:
            return int(round(self.vel_ticks_s / TICKS_PER_S_PER_VEL_UNIT))
        if addr == ADDR_MOVING:
            return int(self.vel_ticks_s != 0.0)
        if addr == ADDR_MOVING_STATUS:
            return 2 if self.vel_ticks_s != 0.0 else 1
        if addr == ADDR_PRESENT_LOAD:
            return self._load()
        return self.registers.get(addr, 0)

    def write(self, addr: int, value: int) -> None:
        self.registers[addr] = value
        if addr == ADDR_GOAL_POSITION:
            self.goals.append(value)
        if addr == ADDR_HELLO_CALIBRATED:
            self.calibrated = bool(value)

    def _held_open(self, goal: float) -> bool:
        """Resting on the object with the goal beyond it: the fingers press and cannot close further."""
        block = self.blocked_at_ticks
        return block is not None and abs(self.pos_ticks - block) < 1 and (goal - block) * self._side < 0

    def _load(self) -> int:
        goal = self._goal()
        if goal is not None and self._held_open(goal):
            return int(math.copysign(400, goal - self.pos_ticks))  # pressing on the object (~40 % load)
        return 0

    def _goal(self) -> float | None:
        if self.stuck or self.hardware.runstop or not self.registers.get(ADDR_TORQUE_ENABLE):
            return None
        goal = self.registers.get(ADDR_GOAL_POSITION)
        return None if goal is None else float(goal)

    def advance(self, dt_s: float) -> None:
        goal = self._goal()
        block = self.blocked_at_ticks
        if block is not None and abs(self.pos_ticks - block) >= 1:
            self._side = math.copysign(1.0, self.pos_ticks - block)
        if goal is None or abs(goal - self.pos_ticks) < 0.5 or self._held_open(goal):
            self.vel_ticks_s = 0.0
            return
        speed = (self.registers.get(ADDR_PROFILE_VELOCITY) or 200) * TICKS_PER_S_PER_VEL_UNIT
        new = self.pos_ticks + math.copysign(min(speed * dt_s, abs(goal - self.pos_ticks)), goal - self.pos_ticks)
        if block is not None and (self.pos_ticks - block) * (new - block) < 0:
            new = block
        self.vel_ticks_s = (new - self.pos_ticks) / dt_s
        self.pos_ticks = new


class DxlPortHandler:
    """dynamixel_sdk.port_handler.PortHandler over the emulated bus (servos appear at first use)."""

    def __init__(self, port_name: str) -> None:
        hardware = Hardware.current
        if hardware is None or port_name not in hardware.dxl_ports:
            raise serial.SerialException(2, f"could not open port {port_name}")
        self.port_name = port_name
        self.hardware = hardware
        self.is_open = False

    def openPort(self) -> bool:  # noqa: N802 - the SDK's names
        self.is_open = True
        return True

    def closePort(self) -> None:  # noqa: N802
        self.is_open = False

    def setBaudRate(self, baudrate: int) -> bool:  # noqa: N802
        return True

    def servo(self, dxl_id: int) -> Servo:
        return self.hardware.servo(self.port_name, dxl_id)


class DxlPacketHandler:
    """dynamixel_sdk.packet_handler.PacketHandler(2.0): register reads and writes, ping, reboot."""

    def __init__(self, protocol_version: float = 2.0) -> None:
        assert protocol_version == 2.0

    def ping(self, port: DxlPortHandler, dxl_id: int) -> tuple[int, int, int]:
        return port.servo(dxl_id).read(ADDR_MODEL_NUMBER), 0, 0

    def reboot(self, port: DxlPortHandler, dxl_id: int) -> tuple[int, int]:
        return 0, 0

    def _read(self, port: DxlPortHandler, dxl_id: int, addr: int, size: int) -> tuple[int, int, int]:
        return port.servo(dxl_id).read(addr) & ((1 << (8 * size)) - 1), 0, 0

    def _write(self, port: DxlPortHandler, dxl_id: int, addr: int, value: int, size: int) -> tuple[int, int]:
        value = int(value) & ((1 << (8 * size)) - 1)
        if size == 4 and value & 0x80000000:
            value -= 1 << 32
        port.servo(dxl_id).write(addr, value)
        return 0, 0

    def read1ByteTxRx(self, port, dxl_id, addr):  # noqa: N802, ANN001, ANN201 - the SDK's signatures
        return self._read(port, dxl_id, addr, 1)

    def read2ByteTxRx(self, port, dxl_id, addr):  # noqa: N802, ANN001, ANN201
        return self._read(port, dxl_id, addr, 2)

    def read4ByteTxRx(self, port, dxl_id, addr):  # noqa: N802, ANN001, ANN201
        return self._read(port, dxl_id, addr, 4)

    def write1ByteTxRx(self, port, dxl_id, addr, data):  # noqa: N802, ANN001, ANN201
        return self._write(port, dxl_id, addr, data, 1)

    def write2ByteTxRx(self, port, dxl_id, addr, data):  # noqa: N802, ANN001, ANN201
        return self._write(port, dxl_id, addr, data, 2)

    def write4ByteTxRx(self, port, dxl_id, addr, data):  # noqa: N802, ANN001, ANN201
        return self._write(port, dxl_id, addr, data, 4)


class DxlGroupSyncRead:
    """dynamixel_sdk.group_sync_read.GroupSyncRead: one register of several servos per transaction."""

    def __init__(self, port: DxlPortHandler, ph: DxlPacketHandler, start_address: int, data_length: int) -> None:
        self.port, self.start_address, self.data_length = port, start_address, data_length
        self.ids: list[int] = []
        self.data: dict[int, int] = {}

    def addParam(self, dxl_id: int) -> bool:  # noqa: N802
        self.ids.append(dxl_id)
        return True

    def txRxPacket(self) -> int:  # noqa: N802
        size = self.data_length
        self.data = {i: self.port.servo(i).read(self.start_address) & ((1 << (8 * size)) - 1) for i in self.ids}
        return 0

    def isAvailable(self, dxl_id: int, address: int, data_length: int) -> bool:  # noqa: N802
        return dxl_id in self.data

    def getData(self, dxl_id: int, address: int, data_length: int) -> int:  # noqa: N802
        return self.data[dxl_id]


# -- the whole robot's hardware ------------------------------------------------------------------


class Hardware:
    """Every board and servo of one emulated SE3 Stretch, and the simulated time they share."""

    current: Hardware | None = None

    def __init__(self, *, homed: bool = True, runstop: bool = False, voltage_v: float = 12.4) -> None:
        self.now_s = 0.0
        self.runstop = runstop
        self.boards: dict[str, Any] = {
            "/dev/hello-motor-lift": StepperBoard(self, calibrated=homed),
            "/dev/hello-motor-arm": StepperBoard(self, calibrated=homed),
            "/dev/hello-motor-left-wheel": StepperBoard(self),
            "/dev/hello-motor-right-wheel": StepperBoard(self),
            "/dev/hello-pimu": PimuBoard(self, voltage_v=voltage_v),
            "/dev/hello-wacc": WaccBoard(self),
        }
        self.dxl_ports = {"/dev/hello-dynamixel-head", "/dev/hello-dynamixel-wrist"}
        self.servos: dict[tuple[str, int], Servo] = {}
        self.homed = homed
        self.gripper.pos_ticks = (50 + 100) * 32.79  # half open: SE3 gripper zero_t 3279 ticks, 32.79 ticks/pct

    @property
    def gripper(self) -> Servo:
        """The SE3 stretch gripper: id 14 on the wrist's Dynamixel bus."""
        return self.servo("/dev/hello-dynamixel-wrist", 14)

    @property
    def now_us(self) -> int:
        return int(self.now_s * 1e6) + 1

    def board(self, name: str) -> Any:
        return self.boards[f"/dev/hello-motor-{name}" if not name.startswith("/") else name]

    def servo(self, port: str, dxl_id: int) -> Servo:
        key = (port, dxl_id)
        if key not in self.servos:
            self.servos[key] = Servo(dxl_id, self, calibrated=self.homed)
        return self.servos[key]

    def advance(self, dt_s: float) -> None:
        """Let dt_s of simulated time pass: every motor moves."""
        self.now_s += dt_s
        for board in self.boards.values():
            if isinstance(board, StepperBoard):
                board.advance(dt_s)
        for servo in self.servos.values():
            servo.advance(dt_s)

"""The Go2's low-level messages as arrays (:mod:`riskloco.deploy.sdk`): ``LowState_`` ->
:class:`Go2State`, a ``LowCmd_`` made, filled and checked (head, level flag, CRC), the
bridge's ``LowState_`` / ``SportModeState_`` / ``WirelessController_`` samples, and the
remote's 40 raw bytes.

The remote: ``LowState_.wireless_remote`` holds the remote's 40 raw bytes (Unitree's
``xRockerBtnDataStruct``: ``head[2]``, a 16-bit key field, then little-endian floats ``lx``,
``rx``, ``ry``, ``L2``, ``ly``, then 16 idle bytes); :func:`parse_wireless_remote` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from riskloco.deploy.crc import lowcmd_crc
from riskloco.deploy.dds import require

__all__ = [
    "HEAD",
    "LEVEL_LOW",
    "MODE_OFF",
    "MODE_SERVO",
    "POS_STOP",
    "REMOTE_KEYS",
    "REMOTE_SIZE",
    "VEL_STOP",
    "Go2State",
    "RemoteState",
    "check_lowcmd",
    "fill_lowcmd",
    "lowcmd_arrays",
    "lowstate_to_state",
    "new_joystick",
    "new_lowcmd",
    "new_lowstate",
    "new_sportstate",
    "pack_wireless_remote",
    "parse_wireless_remote",
]

REMOTE_KEYS = {
    "R1": 0,
    "L1": 1,
    "start": 2,
    "select": 3,
    "R2": 4,
    "L2": 5,
    "F1": 6,
    "F2": 7,
    "A": 8,
    "B": 9,
    "X": 10,
    "Y": 11,
    "up": 12,
    "right": 13,
    "down": 14,
    "left": 15,
}
"""Bits of the remote's 16-bit key field (Unitree's ``xKeySwitchUnion``; the same in
``WirelessController_.keys`` and in bytes 2-3 of ``LowState_.wireless_remote``)."""

HEAD = (0xFE, 0xEF)
"""``LowCmd_.head`` of every low-level command (Unitree's Go2 examples)."""
LEVEL_LOW = 0xFF
"""``LowCmd_.level_flag`` for low-level control."""
MODE_SERVO = 0x01
"""``MotorCmd_.mode``: the motor runs its PD + feed-forward law."""
MODE_OFF = 0x00
"""``MotorCmd_.mode``: the motor is off (no torque)."""
POS_STOP = 2.146e9
"""``q`` of an unused motor slot (Unitree's ``PosStopF``)."""
VEL_STOP = 16000.0
"""``dq`` of an unused motor slot (Unitree's ``VelStopF``)."""

# ------------------------------------------------------------------------ message conversion


@dataclass
class Go2State:
    """One ``LowState_`` as arrays, in SDK joint order (FR, FL, RR, RL)."""

    q: np.ndarray  # [12] joint positions (rad)
    dq: np.ndarray  # [12] joint velocities (rad/s)
    tau_est: np.ndarray  # [12] estimated joint torques (N m)
    quat: np.ndarray  # [4] IMU orientation (w, x, y, z), base to world
    gyro: np.ndarray  # [3] base angular velocity, base frame (rad/s)
    accel: np.ndarray  # [3] IMU accelerometer, base frame (m/s^2)
    foot_force: np.ndarray  # [4] FR, FL, RR, RL (raw units)
    tick: int = 0
    arrival: float = 0.0  # time.perf_counter() when it arrived
    wireless_remote: bytes = field(default=b"", repr=False)

    def is_valid(self) -> tuple[bool, str]:
        """``(True, "")`` when every value is finite and the quaternion is a unit one."""
        for name in ("q", "dq", "quat", "gyro"):
            if not np.all(np.isfinite(getattr(self, name))):
                return False, f"non-finite {name}"
        n = float(np.linalg.norm(self.quat))
        if not 0.9 < n < 1.1:
            return False, f"IMU quaternion norm {n:.3g} (expected 1)"
        return True, ""


def lowstate_to_state(msg: Any, arrival: float = 0.0) -> Go2State:
    """A ``LowState_`` sample as a :class:`Go2State` (the first 12 motor slots)."""
    ms = msg.motor_state
    q = np.fromiter((ms[i].q for i in range(12)), np.float64, 12)
    dq = np.fromiter((ms[i].dq for i in range(12)), np.float64, 12)
    tau = np.fromiter((ms[i].tau_est for i in range(12)), np.float64, 12)
    imu = msg.imu_state
    return Go2State(
        q=q,
        dq=dq,
        tau_est=tau,
        quat=np.asarray(imu.quaternion, np.float64),
        gyro=np.asarray(imu.gyroscope, np.float64),
        accel=np.asarray(imu.accelerometer, np.float64),
        foot_force=np.asarray(msg.foot_force, np.float64),
        tick=int(msg.tick),
        arrival=arrival,
        wireless_remote=bytes(msg.wireless_remote),
    )


def new_lowcmd() -> Any:
    """A ``LowCmd_`` with the Go2's header, every motor slot stopped (``MODE_OFF``, PosStop,
    VelStop, zero gains), and a valid CRC."""
    dds_ = require()
    motors = [
        dds_.MotorCmd_(
            mode=MODE_OFF, q=POS_STOP, dq=VEL_STOP, tau=0.0, kp=0.0, kd=0.0, reserve=[0, 0, 0]
        )
        for _ in range(20)
    ]
    cmd = dds_.LowCmd_(
        head=list(HEAD),
        level_flag=LEVEL_LOW,
        frame_reserve=0,
        sn=[0, 0],
        version=[0, 0],
        bandwidth=0,
        motor_cmd=motors,
        bms_cmd=dds_.BmsCmd_(off=0, reserve=[0, 0, 0]),
        wireless_remote=[0] * 40,
        led=[0] * 12,
        fan=[0, 0],
        gpio=0,
        reserve=0,
        crc=0,
    )
    cmd.crc = lowcmd_crc(cmd)
    return cmd


def fill_lowcmd(
    cmd: Any,
    q: np.ndarray,
    dq: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    tau: np.ndarray,
    mode: int = MODE_SERVO,
) -> Any:
    """Write the 12 Go2 motor slots of ``cmd`` (arrays [12], SDK order) and its CRC."""
    q, dq, kp, kd, tau = (
        np.asarray(a, np.float64).reshape(12).tolist() for a in (q, dq, kp, kd, tau)
    )
    mc = cmd.motor_cmd
    for i in range(12):
        m = mc[i]
        m.mode = mode
        m.q = q[i]
        m.dq = dq[i]
        m.kp = kp[i]
        m.kd = kd[i]
        m.tau = tau[i]
    cmd.crc = lowcmd_crc(cmd)
    return cmd


def lowcmd_arrays(cmd: Any) -> dict[str, np.ndarray]:
    """The 12 Go2 motor slots of a ``LowCmd_``: ``mode, q, dq, kp, kd, tau`` arrays [12]."""
    mc = cmd.motor_cmd[:12]
    return {
        k: np.array([getattr(m, k) for m in mc], dtype=np.int64 if k == "mode" else np.float64)
        for k in ("mode", "q", "dq", "kp", "kd", "tau")
    }


def new_lowstate() -> Any:
    """A zero ``LowState_`` (the bridge fills it)."""
    from unitree_sdk2py.idl.default import unitree_go_msg_dds__LowState_

    require()
    return unitree_go_msg_dds__LowState_()


def new_sportstate() -> Any:
    """A zero ``SportModeState_`` (the bridge fills it)."""
    from unitree_sdk2py.idl.default import unitree_go_msg_dds__SportModeState_

    require()
    return unitree_go_msg_dds__SportModeState_()


def new_joystick(lx: float = 0.0, ly: float = 0.0, rx: float = 0.0, ry: float = 0.0, keys: int = 0):
    """A ``WirelessController_`` sample (sticks in [-1, 1], ``keys`` a bit field)."""
    dds_ = require()
    return dds_.WirelessController_(lx=lx, ly=ly, rx=rx, ry=ry, keys=keys)


# ------------------------------------------------------------------------ the remote

_REMOTE_FORMAT = "<2BH5f16x"
"""``xRockerBtnDataStruct``: head[2], keys (uint16), lx, rx, ry, L2, ly (float32), idle[16]."""
REMOTE_SIZE = 40


@dataclass(frozen=True)
class RemoteState:
    """The Go2 remote's sticks (each in [-1, 1]), its analogue L2 and its keys (a bit field,
    :data:`REMOTE_KEYS`)."""

    lx: float = 0.0
    ly: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    l2: float = 0.0
    keys: int = 0
    empty: bool = True  # every byte zero: nothing from the remote

    def pressed(self, key: str) -> bool:
        return bool(self.keys >> REMOTE_KEYS[key] & 1)

    def key_names(self) -> list[str]:
        return [k for k, b in REMOTE_KEYS.items() if self.keys >> b & 1]


def parse_wireless_remote(raw: bytes | bytearray | list[int]) -> RemoteState:
    """``LowState_.wireless_remote`` (40 bytes) as a :class:`RemoteState`; a non-finite stick
    reads as 0 (a corrupted sample must not command anything)."""
    import math
    import struct

    b = bytes(bytearray(raw))
    if len(b) != REMOTE_SIZE:
        raise ValueError(f"wireless_remote must have {REMOTE_SIZE} bytes, got {len(b)}")
    _, _, keys, lx, rx, ry, l2, ly = struct.unpack(_REMOTE_FORMAT, b)

    def fin(v: float) -> float:
        return v if math.isfinite(v) else 0.0

    return RemoteState(fin(lx), fin(ly), fin(rx), fin(ry), fin(l2), int(keys), not any(b))


def pack_wireless_remote(
    lx: float = 0.0,
    ly: float = 0.0,
    rx: float = 0.0,
    ry: float = 0.0,
    keys: int = 0,
    l2: float = 0.0,
) -> list[int]:
    """The 40 bytes a Go2 puts in ``LowState_.wireless_remote`` for these sticks and keys (the
    sim bridge's remote); the head bytes stay 0."""
    import struct

    return list(struct.pack(_REMOTE_FORMAT, 0, 0, int(keys) & 0xFFFF, lx, rx, ry, l2, ly))


# ------------------------------------------------------------------------ command checks


_UNITREE_CRC: Any = None


def check_lowcmd(cmd: Any) -> str | None:
    """Why a Go2 would not take this ``LowCmd_`` (None: it would): the head must be FE EF,
    ``level_flag`` 0xFF, and ``crc`` what Unitree's own CRC (``unitree_sdk2py.utils.crc``,
    not this project's :mod:`riskloco.deploy.crc`) computes. The sim bridge drops a command
    for which this is not None."""
    if tuple(cmd.head) != HEAD:
        return f"head {bytes(bytearray(cmd.head)).hex(' ')} (expected fe ef)"
    if int(cmd.level_flag) != LEVEL_LOW:
        return f"level_flag {int(cmd.level_flag):#04x} (expected 0xff)"
    global _UNITREE_CRC
    if _UNITREE_CRC is None:  # CRC() loads its C library again at every call: keep one
        require()
        from unitree_sdk2py.utils.crc import CRC

        _UNITREE_CRC = CRC()
    want = _UNITREE_CRC.Crc(cmd)
    if int(cmd.crc) != want:
        return f"crc {int(cmd.crc):#010x} (expected {want:#010x})"
    return None

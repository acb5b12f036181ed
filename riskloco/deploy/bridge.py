"""``riskloco sim-bridge``: the Go2 in MuJoCo behind the robot's own DDS topics.

A rehearsal of the real robot for ``riskloco deploy`` (the same idea as Unitree's MuJoCo
simulator, written here on this project's model): one world of :class:`riskloco.sim.BatchSim`
(the project's Go2 model, scenes and motor model, unchanged) steps in real time at
``rate_hz`` (200 Hz = the training's physics step of 5 ms), and

* at every physics step applies the newest valid ``rt/lowcmd`` as the Go2's motors do: per
  joint ``tau = tau_ff + kp (q - q_m) + kd (dq - dq_m)``, with the gains of the message,
  inside the model's torque limits (and its motor model's torque-speed envelope). A command
  the robot would drop is dropped and counted (:func:`riskloco.deploy.sdk.check_lowcmd`: a
  head other than FE EF, a ``level_flag`` other than 0xFF, a CRC other than Unitree's own
  library computes). Motors in ``MODE_OFF``, and all motors before the first command, give
  no torque: the robot starts limp and settles on the ground, as a Go2 switched to
  low-level mode does;
* publishes ``rt/lowstate`` at ``state_hz`` (500 Hz, the Go2's rate; the newest physics
  state each time, so two or three messages in a row carry the same physics step): joint q,
  dq, estimated torque; IMU quaternion, gyro, accelerometer; foot force; the simulated
  remote in ``wireless_remote`` (from ``rt/sim/remote``, which tests and rehearsals publish);
* answers the motion switcher's RPC (``rt/api/motion_switcher``: CheckMode, SelectMode,
  ReleaseMode, the API version) and, while a built-in controller "owns the motors", the
  sport service's (``rt/api/sport``: StandDown and the others answer 0). By default the
  robot is released (``sport_mode`` ""), as a Go2 set up for low-level control: no
  ``rt/sportmodestate`` (a released Go2 does not publish it). With ``sport_mode="normal"``
  (a Go2 after boot) CheckMode names that mode, ``rt/sportmodestate`` is published (base
  position and velocity, the on-board estimate's fields), and ``rt/lowcmd`` is counted but
  not applied (the built-in controller itself is not simulated); ReleaseMode releases it
  ``release_delay_s`` later. ``sport_state`` publishes ``rt/sportmodestate`` when released
  too (a firmware that keeps it).

The message law above reaches BatchSim's PD actuators exactly: with kp > 0 the target
becomes ``q + (kd dq + tau_ff) / kp``; with kp = 0 (damping) a stiffness of 1e-6 N m/rad is
used with the target offset so that the force is ``tau_ff + kd (dq - dq_m)`` to within
1e-6 N m per rad of motion in one 5 ms step.

What the bridge does not model: the robot's own state estimator (the sport-mode velocity is
the simulator's true velocity) and its locomotion controller, sensor noise and bias, the
foot-force sensor's units (a foot in contact reports its share of the robot's weight in N,
from the simulator's contact flags, else 0; a Go2 reports uncalibrated raw counts), the
state between physics steps (held, not interpolated).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from riskloco.deploy import sdk
from riskloco.deploy.robot import MODEL_FROM_SDK, model_to_sdk
from riskloco.deploy.signals import SPORT_VELOCITY_FRAMES
from riskloco.domains import SEED, Checked, Int, Maybe, OneOf, Real, Text
from riskloco.paths import OutputFile
from riskloco.robots.go2 import VARIANTS

__all__ = [
    "BridgeConfig",
    "SimBridge",
    "motor_law_to_pd",
    "go2_sensors",
    "SCENES",
    "START_POSES",
    "KP_FLOOR",
]

SCENES = {"flat": "plane", "rough": "rough", "incline": "incline", "ramp": "ramp", "grass": "grass"}
"""Bridge scene names -> :class:`riskloco.sim.SceneConfig` kinds."""
KP_FLOOR = 1e-6
"""Stiffness used for kp = 0 commands (BatchSim's PD needs kp > 0)."""
ROBOT_MASS = 15.206
LYING_POSE = np.array([0.0, 1.36, -2.65] * 4)
"""Joint positions (model order) of a Go2 lying down (Unitree's stand-up example starts here)."""
GRAVITY = 9.81


START_POSES = ("lying", "stand")
"""The bridge's initial poses (:attr:`BridgeConfig.start`)."""


@dataclass(frozen=True, repr=False)
class ModeName(Text):
    """The name of a built-in controller as the motion switcher gives it, or empty (none):
    at most 32 characters, no leading or trailing whitespace, no control characters. A kind
    of :class:`~riskloco.domains.Text` that allows the empty name."""

    empty: bool = True

    def ok(self, v: Any) -> bool:
        return super().ok(v) and v == v.strip() and len(v) <= 32

    def describe(self) -> str:
        return (
            "a mode name (at most 32 characters, no leading or trailing spaces, no control "
            "characters) or empty"
        )


_RATE = Real(50.0, 2000.0)


@dataclass(frozen=True)
class BridgeConfig(Checked):
    """The simulated robot behind the DDS topics (a checked config: every field declares its
    domain, checked at construction)."""

    scene: Annotated[str, OneOf(tuple(SCENES))] = "flat"
    """Terrain: flat, rough, incline, ramp or grass (riskloco.sim scenes)."""
    variant: Annotated[str, OneOf(VARIANTS)] = "fast"
    """Contact model: fast (the training's) or accurate."""
    interface: Annotated[str, Text()] = "lo"
    """Network interface for DDS (keep `lo`: the bridge is a local rehearsal)."""
    domain_id: Annotated[int, Int(0, sdk.MAX_DOMAIN_ID)] = 0
    """DDS domain id (0 is the Go2's)."""
    rate_hz: Annotated[float, _RATE] = 200.0
    """Physics steps per second; 200 Hz is the training's 5 ms step."""
    state_hz: Annotated[float, _RATE] = 500.0
    """rt/lowstate messages per second (the Go2 publishes at 500 Hz)."""
    duration_s: Annotated[float | None, Maybe(Real(0.0, lo_open=True))] = None
    """Stop after this many seconds (None: until Ctrl-C / SIGTERM)."""
    record: Annotated[str | None, Maybe(OutputFile(suffixes=(".npz",)))] = None
    """Write the true base trajectory (.npz) here at exit."""
    sport_velocity_frame: Annotated[str, OneOf(SPORT_VELOCITY_FRAMES)] = "world"
    """Frame of rt/sportmodestate's velocity: world (as in Unitree's own MuJoCo bridge) or body."""
    seed: Annotated[int, SEED] = 0
    """Scene seed (rough heights, grass obstacles)."""
    rt_priority: Annotated[int, Int(0, 99)] = 0
    """Run under SCHED_RR at this priority (1..99, needs root or CAP_SYS_NICE; 0: off)."""
    sport_mode: Annotated[str, ModeName()] = ""
    """The built-in controller that owns the motors at start, as the motion switcher names it
    ("": released, the default; "normal": a Go2 after boot)."""
    sport_state: bool = False
    """Publish rt/sportmodestate while released too (a firmware that keeps it; with a
    sport mode it is published anyway)."""
    release_delay_s: Annotated[float, Real(0.0, 10.0)] = 0.3
    """ReleaseMode takes effect this long after it is answered (s)."""
    start: Annotated[str, OneOf(START_POSES)] = "lying"
    """Initial pose: lying (legs folded, on the ground, as a Go2 in damping mode) or stand
    (the training's spawn: home pose, base 0.4 m up; limp until the first command)."""


def motor_law_to_pd(
    q: np.ndarray,
    dq: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    tau: np.ndarray,
    q_meas: np.ndarray,
    on: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(target, kp_eff, kd_eff) [12] for a PD actuator ``kp_eff (target - q) - kd_eff dq`` that
    gives the motor law ``tau + kp (q - q_m) + kd (dq - dq_m)`` at the measured ``q_meas``
    (exactly where kp > 0; with kp = 0 the stiffness KP_FLOOR remains). Joints with
    ``on`` False (MODE_OFF) get no torque."""
    q, dq, kp, kd, tau, q_meas = (np.asarray(a, np.float64) for a in (q, dq, kp, kd, tau, q_meas))
    on = np.ones(12, bool) if on is None else np.asarray(on, bool)
    kp_eff = np.where(on, np.maximum(kp, KP_FLOOR), KP_FLOOR)
    kd_eff = np.where(on, kd, 0.0)
    ff = np.where(on, kd * np.where(kd > 0, dq, 0.0) + tau, 0.0)
    stiff = on & (kp >= KP_FLOOR)
    target = np.where(stiff, q, q_meas) + ff / kp_eff
    return target, kp_eff, kd_eff


def _quat_to_rpy(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def go2_sensors(frame: Any, prev_vel_w: np.ndarray, dt: float, world: int = 0) -> dict:
    """What the bridge publishes of one world of a :class:`riskloco.sim.SimFrame`, in SDK
    joint order: ``q``, ``dq``, ``tau`` [12]; ``quat`` [4] (w, x, y, z); ``gyro`` [3] (base
    frame); ``accel`` [3] (the specific force in the base frame, ``R^T (a_w + g)``, with a_w
    the world velocity's difference from ``prev_vel_w`` over ``dt``); ``foot_force`` [4]
    (FR, FL, RR, RL: a foot in contact carries its share of the weight in N, else 0);
    ``contact`` [4] bool; and the true ``v_b``, ``v_w`` [3] (base and world frame)."""
    f = frame
    q = model_to_sdk(f.joint_pos[world].numpy().astype(np.float64))
    dq = model_to_sdk(f.joint_vel[world].numpy().astype(np.float64))
    tau = model_to_sdk(f.joint_torque[world].numpy().astype(np.float64))
    quat = f.base_quat_w[world].numpy().astype(np.float64)
    gyro = f.base_ang_vel_b[world].numpy().astype(np.float64)
    v_b = f.base_lin_vel_b[world].numpy().astype(np.float64)
    R = _rot(quat)
    v_w = R @ v_b
    acc_w = (v_w - np.asarray(prev_vel_w, np.float64)) / dt
    accel_b = R.T @ (acc_w + np.array([0.0, 0.0, GRAVITY]))
    contact = f.foot_contact[world].numpy()[[1, 0, 3, 2]]  # FL,FR,RL,RR -> FR,FL,RR,RL
    n_c = max(1, int(contact.sum()))
    force = np.where(contact, ROBOT_MASS * GRAVITY / n_c, 0.0)
    return {
        "q": q,
        "dq": dq,
        "tau": tau,
        "quat": quat,
        "gyro": gyro,
        "accel": accel_b,
        "foot_force": np.round(force),
        "contact": contact.astype(bool),
        "v_b": v_b,
        "v_w": v_w,
    }


class _SportService:
    """The sport service's RPC while a built-in controller runs (every API answers 0, nothing
    moves: the controller is not simulated); released, it does not answer, as on a Go2."""

    API_IDS = tuple(range(1001, 1063))

    def __init__(self, bridge: SimBridge):
        self.bridge = bridge
        self.calls: list[int] = []

    def handlers(self) -> dict[int, Any]:
        return {i: (lambda p, i=i: self._call(i, p)) for i in self.API_IDS}

    def _call(self, api_id: int, _param: str) -> tuple[int, str] | None:
        if not self.bridge.current_mode():
            return None
        self.calls.append(api_id)
        return 0, ""


class SimBridge:
    """One simulated Go2 on DDS. :meth:`run` steps it in real time until stopped;
    :meth:`tick` is one physics step (apply the newest command, step, publish)."""

    def __init__(self, cfg: BridgeConfig):
        from riskloco.sim import BatchSim, SceneConfig, SimConfig

        dds_ = sdk.require()
        self.cfg = cfg
        self.scheduler = sdk.set_realtime_priority(cfg.rt_priority)  # before DDS threads start
        self.dt = 1.0 / cfg.rate_hz
        self.sim = BatchSim(
            SimConfig(
                variant=cfg.variant,
                scene=SceneConfig(kind=SCENES[cfg.scene], seed=cfg.seed),
                dt=self.dt,
                decimation=1,
                nthread=1,
            ),
            num_worlds=1,
            seed=cfg.seed,
        )
        self.part = sdk.Participant(cfg.domain_id, cfg.interface)
        self.pub_low = self.part.writer(sdk.TOPIC_LOWSTATE, dds_.LowState_)
        self.pub_sport = self.part.writer(sdk.TOPIC_SPORTSTATE, dds_.SportModeState_)
        self.sub_cmd = self.part.reader(sdk.TOPIC_LOWCMD, dds_.LowCmd_)
        self.sub_remote = self.part.reader(sdk.TOPIC_SIM_REMOTE, dds_.WirelessController_)
        self.low = sdk.new_lowstate()
        self.sport = sdk.new_sportstate()
        self._mode_lock = threading.Lock()
        self.sport_mode = cfg.sport_mode
        self._release_at: float | None = None
        self.mode_log: list[tuple[float, str, str]] = []  # (wall time, call, mode after)
        self.ms_server = sdk.RpcServer(
            self.part,
            sdk.SERVICE_MOTION_SWITCHER,
            {
                sdk.API_CHECK_MODE: self._check_mode,
                sdk.API_SELECT_MODE: self._select_mode,
                sdk.API_RELEASE_MODE: self._release_mode,
            },
        )
        self.sport_server = sdk.RpcServer(
            self.part, sdk.SERVICE_SPORT, _SportService(self).handlers()
        )
        self.steps = 0
        self.states_published = 0
        self.cmds_applied = 0
        self.crc_errors = 0
        self.header_errors = 0
        self.cmds_in_sport_mode = 0
        self.last_rejection: str | None = None
        self.overruns = 0
        self._remote_seq = 0
        self._cmd_seq = 0
        self._gains: tuple[bytes, bytes] | None = None
        self._cmd = None  # the last valid command's arrays
        self._stop = False
        self._prev_vel_w = np.zeros(3)
        self._rows: list[np.ndarray] = []
        self.fell_at: float | None = None
        self._stood = False
        self._reset_pose(cfg.start)
        self._passive()

    def _reset_pose(self, start: str) -> None:
        import torch

        from riskloco.sim.batch import foot_positions

        qpos = self.sim.default_qpos.numpy().astype(np.float64)[None].copy()
        if start == "lying":  # folded legs, trunk low, feet on the ground
            qpos[0, 7:] = LYING_POSE
            feet = foot_positions(qpos)[0]
            ground = self.sim.ground_height_np(feet[:, 0], feet[:, 1])
            qpos[0, 2] += float(np.max(ground - feet[:, 2])) + 0.022 + 0.002
        self.sim.reset_worlds(
            torch.tensor([0]), torch.as_tensor(qpos, dtype=torch.float32), torch.zeros(1, 18)
        )
        self.frame = self.sim.frame()

    # ------------------------------------------------------------------ motion switcher

    def current_mode(self) -> str:
        """The built-in controller that owns the motors ("" once released)."""
        with self._mode_lock:
            if self._release_at is not None and time.perf_counter() >= self._release_at:
                self.sport_mode, self._release_at = "", None
            return self.sport_mode

    def _log_mode(self, call: str) -> None:
        self.mode_log.append((time.time(), call, self.sport_mode))

    def _check_mode(self, _param: str) -> tuple[int, str]:
        import json

        mode = self.current_mode()
        with self._mode_lock:
            self._log_mode("CheckMode")
        return 0, json.dumps({"form": "0", "name": mode})

    def _select_mode(self, param: str) -> tuple[int, str]:
        import json

        try:
            name = str(json.loads(param)["name"])
        except (ValueError, KeyError, TypeError):
            return 7001, ""  # the motion switcher's "request parameter error"
        with self._mode_lock:
            self.sport_mode, self._release_at = name, None
            self._log_mode("SelectMode")
        return 0, ""

    def _release_mode(self, _param: str) -> tuple[int, str]:
        with self._mode_lock:
            if self.sport_mode and self._release_at is None:
                self._release_at = time.perf_counter() + self.cfg.release_delay_s
            self._log_mode("ReleaseMode")
        return 0, ""

    # ------------------------------------------------------------------ motors

    def _set_gains(self, kp: np.ndarray, kd: np.ndarray) -> None:
        key = (kp.tobytes(), kd.tobytes())
        if key != self._gains:
            self.sim.set_pd_gains(kp[None], kd[None])
            self._gains = key

    def _passive(self) -> np.ndarray:
        self._set_gains(np.full(12, KP_FLOOR), np.zeros(12))
        return self.frame.joint_pos[0].numpy().astype(np.float64)

    def _apply_command(self) -> np.ndarray:
        """The newest valid LowCmd_ as (model-order) PD targets; sets the gains."""
        msg, _, seq = self.sub_cmd.latest()
        if msg is not None and seq != self._cmd_seq:
            self._cmd_seq = seq
            why = sdk.check_lowcmd(msg)
            if why is not None:
                self.last_rejection = why
                if why.startswith("crc"):
                    self.crc_errors += 1
                else:
                    self.header_errors += 1
            elif self.current_mode():
                self.cmds_in_sport_mode += 1  # the built-in controller owns the motors
            else:
                self._cmd = sdk.lowcmd_arrays(msg)
                self.cmds_applied += 1
        q_m_model = self.frame.joint_pos[0].numpy().astype(np.float64)
        if self._cmd is None or self.current_mode():
            return self._passive()
        c = self._cmd
        q_m = model_to_sdk(q_m_model)
        tgt, kp, kd = motor_law_to_pd(
            c["q"], c["dq"], c["kp"], c["kd"], c["tau"], q_m, on=c["mode"] == sdk.MODE_SERVO
        )
        self._set_gains(kp[MODEL_FROM_SDK], kd[MODEL_FROM_SDK])
        return tgt[MODEL_FROM_SDK]

    # ------------------------------------------------------------------ publish

    def _sense(self, sim_t: float) -> None:
        """Fill the messages from the simulator's state after a physics step (and publish
        rt/sportmodestate when a sport mode runs, or with ``sport_state``)."""
        f = self.frame
        s = go2_sensors(f, self._prev_vel_w, self.dt)
        self._prev_vel_w = s["v_w"]
        q, dq, tau, quat, gyro = s["q"], s["dq"], s["tau"], s["quat"], s["gyro"]
        accel_b, force, v_w, v_b = s["accel"], s["foot_force"], s["v_w"], s["v_b"]
        R = _rot(quat)
        rpy = _quat_to_rpy(*quat)

        low = self.low
        imu = low.imu_state
        imu.quaternion = quat.tolist()
        imu.gyroscope = gyro.tolist()
        imu.accelerometer = accel_b.tolist()
        imu.rpy = list(rpy)
        ms = low.motor_state
        ql, dql, tl = q.tolist(), dq.tolist(), tau.tolist()
        for i in range(12):
            m = ms[i]
            m.mode = sdk.MODE_SERVO
            m.q, m.dq, m.tau_est = ql[i], dql[i], tl[i]
        low.foot_force = [int(x) for x in np.round(force)]
        low.foot_force_est = list(low.foot_force)

        sp = self.sport
        sp.stamp.sec = int(sim_t)
        sp.stamp.nanosec = int((sim_t % 1.0) * 1e9)
        sp.imu_state = imu
        sp.mode = 0
        pos = f.base_pos_w[0].numpy().astype(np.float64)
        sp.position = pos.tolist()
        sp.body_height = float(pos[2] - float(self.sim.ground_height(pos[None, :2])[0]))
        vel = v_w if self.cfg.sport_velocity_frame == "world" else v_b
        sp.velocity = vel.tolist()
        sp.yaw_speed = float((R @ gyro)[2])
        sp.foot_force = list(low.foot_force)
        if self.cfg.sport_state or self.current_mode():
            self.pub_sport.write(sp)

        tilt = math.acos(max(-1.0, min(1.0, R[2, 2])))
        fell = bool(f.base_contact[0]) or tilt > 1.0 or sp.body_height < 0.12
        self._stood = self._stood or sp.body_height > 0.2
        if fell and self._stood and self.fell_at is None:  # a fall after standing up
            self.fell_at = time.time()
        self._rows.append(
            np.concatenate(
                [
                    [time.time(), sim_t],
                    pos,
                    v_b,
                    gyro,
                    quat,
                    [float(fell), float(self._cmd is not None)],
                ]
            )
        )

    def _publish_low(self, t_s: float) -> None:
        """Publish rt/lowstate (the newest physics state) stamped ``t_s`` (tick in ms), with
        the simulated remote's newest sample in ``wireless_remote``."""
        low = self.low
        rm, _, seq = self.sub_remote.latest()
        if rm is not None and seq != self._remote_seq:
            self._remote_seq = seq
            low.wireless_remote = sdk.pack_wireless_remote(
                lx=float(rm.lx), ly=float(rm.ly), rx=float(rm.rx), ry=float(rm.ry), keys=rm.keys
            )
        low.tick = int(round(t_s * 1000.0)) & 0xFFFFFFFF
        self.pub_low.write(low)
        self.states_published += 1

    # ------------------------------------------------------------------ loop

    def step(self) -> None:
        """One physics step: the newest command in, step, the messages filled."""
        import torch

        target = self._apply_command()
        self.frame = self.sim.step(torch.as_tensor(target, dtype=torch.float32)[None])
        self.steps += 1
        self._sense(self.steps * self.dt)

    def tick(self) -> None:
        """One physics step and one rt/lowstate (stamped with the simulated time)."""
        self.step()
        self._publish_low(self.steps * self.dt)

    def stop(self, *_: Any) -> None:
        self._stop = True

    def run(self) -> dict[str, Any]:
        """Step in real time (physics at ``rate_hz``, rt/lowstate at ``state_hz``) until
        ``duration_s``, Ctrl-C or SIGTERM; returns a summary (and writes the record)."""
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        for s in old:
            try:
                signal.signal(s, self.stop)
            except ValueError:  # not the main thread
                old = {}
                break
        dt_pub = 1.0 / self.cfg.state_hz
        t0 = time.perf_counter()
        k_pub = 0
        late_max = 0.0  # the longest a rt/lowstate went out after its time (s)
        last_pub = None
        gap_max = 0.0  # the longest time between two rt/lowstate messages (s)
        try:
            while not self._stop:
                k = self.steps
                if self.cfg.duration_s is not None and k * self.dt >= self.cfg.duration_s:
                    break
                due_step, due_pub = t0 + k * self.dt, t0 + k_pub * dt_pub
                now = time.perf_counter()
                due = min(due_step, due_pub)
                if due > now:
                    time.sleep(due - now)
                    continue
                if now - due > 0.1:  # more than 100 ms behind: start the clock again
                    self.overruns += 1
                    t0 = now - k * self.dt
                    k_pub = int(k * self.dt / dt_pub)
                    continue
                if due_step <= now:
                    self.step()
                if due_pub <= now:
                    self._publish_low(k_pub * dt_pub)
                    k_pub += 1
                    t_pub = time.perf_counter()
                    late_max = max(late_max, t_pub - due_pub)
                    if last_pub is not None:
                        gap_max = max(gap_max, t_pub - last_pub)
                    last_pub = t_pub
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            wall = time.perf_counter() - t0
            self._write_record()
        return {
            "steps": self.steps,
            "sim_s": self.steps * self.dt,
            "wall_s": wall,
            "realtime_factor": self.steps * self.dt / wall if wall > 0 else float("nan"),
            "states_published": self.states_published,
            "state_hz": self.states_published / wall if wall > 0 else float("nan"),
            "state_late_max_ms": 1e3 * late_max,
            "state_gap_max_ms": 1e3 * gap_max,
            "commands_applied": self.cmds_applied,
            "crc_errors": self.crc_errors,
            "header_errors": self.header_errors,
            "last_rejection": self.last_rejection,
            "commands_in_sport_mode": self.cmds_in_sport_mode,
            "sport_mode": self.current_mode(),
            "mode_requests": self.ms_server.requests,
            "mode_calls": [c for _, c, _ in self.mode_log],
            "overruns": self.overruns,
            "fell_after_standing": self.fell_at is not None,  # damping at the end lies it down
            "scheduler": self.scheduler,
        }

    def _write_record(self) -> None:
        if self.cfg.record is None:
            return
        from riskloco.io import atomic_path

        rows = np.array(self._rows) if self._rows else np.zeros((0, 19))
        path = Path(self.cfg.record)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    wall=rows[:, 0],
                    sim_t=rows[:, 1],
                    base_pos=rows[:, 2:5],
                    base_lin_vel_b=rows[:, 5:8],
                    base_ang_vel_b=rows[:, 8:11],
                    base_quat=rows[:, 11:15],
                    fell=rows[:, 15] > 0.5,
                    commanded=rows[:, 16] > 0.5,
                    crc_errors=self.crc_errors,
                    commands_applied=self.cmds_applied,
                )

    def close(self) -> None:
        self.part.close()
        self.sim.close()

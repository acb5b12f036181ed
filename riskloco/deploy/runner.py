"""``riskloco deploy``: a policy on a Go2 over DDS, behind the safety layer.

Before anything moves (nothing is sent in these steps):

1. the first valid ``rt/lowstate`` (within ``connect_timeout_s``);
2. the motion switcher (``rt/api/motion_switcher``, the SDK's ``CheckMode``): no built-in
   controller may own the motors. With ``release_sport_mode`` it is released as Unitree's
   examples do (the sport service's ``StandDown``, then ``ReleaseMode``, until ``CheckMode``
   names no mode); otherwise deploy refuses;
3. the velocity source delivers: ``estimator`` (the default: the project's IMU +
   leg-kinematics estimate, :mod:`riskloco.deploy.estimator`, which needs only
   ``rt/lowstate``) has a finite estimate; ``sport`` has a fresh ``rt/sportmodestate`` (a Go2
   whose sport mode is released does not publish it); ``auto`` as ``estimator``;
4. the operator's go (:mod:`riskloco.deploy.operator`): the remote's START or Enter; the
   remote's B or any other key aborts. ``dry_run`` stops before it (state lines only).

Then the ramp to the home pose, the stand (held until the second go, the remote's A or
Enter, and at least ``stand_s``), and the policy at ``rate_hz`` = 50 (the training's control
rate):

* each tick waits for the first ``rt/lowstate`` that arrives after the tick's time (the Go2
  and the sim bridge publish at 500 Hz), so the policy acts on a state no older than the
  time it takes to compute: the *latency* measured (state in to command out) is the time
  from that sample's arrival to the return of the ``rt/lowcmd`` write;
* the Go2 env's observation (:func:`go2_policy_sizes`) in the training's joint order
  (:class:`riskloco.deploy.robot.PolicyController`; the SDK order FR, FL, RR, RL is mapped
  there and nowhere else). Base linear velocity (``velocity_source``): the estimator (run on
  every ``rt/lowstate`` sample in the DDS reader thread), or ``sport``: the robot's on-board
  estimate in ``rt/sportmodestate`` (world frame by default, rotated into the base frame with
  that message's IMU quaternion; damping when it stops), or ``auto``: the sport-mode
  estimate while it arrives and the estimator otherwise, each switch logged. The estimator
  runs under every source, so the record holds both. Angular velocity: the IMU gyro;
  gravity: from the IMU quaternion;
* the command: the remote's sticks with ``joystick`` (left stick forward/sideways, right
  stick yaw; from ``LowState_.wireless_remote``, ``rt/wirelesscontroller`` as a fallback) or
  the command line;
* :class:`riskloco.deploy.safety.SafetyLayer` turns the policy's joint targets into the
  motors' command (ramp, clamps, damping), sent as ``LowCmd_`` with the policy's PD gains and
  the CRC the robot checks.

Every way out ends in damping held for ``damping_hold_s`` (if anything was sent): the end of
the run, the remote's B or a stop key (at any time, the ramp included), the watchdog, a tilt,
an exception, and the signals SIGINT, SIGTERM, SIGHUP (a dropped ssh session), SIGQUIT and
SIGTSTP (Ctrl-Z: it would otherwise freeze the loop while the motors hold the last command).
A signal after the first is logged (``signal_ignored``) and does not cut the hold short.

Online selection (``--family ... --select eb-ucb --block-steps T``) runs Algorithm 2 on the
robot: each block of T control steps runs the arm the bandit picks, and the block's return
(:class:`HardwareReward`: the env's own reward terms, fed the robot's signals, those the
robot can measure) updates it; the blocks are
:class:`riskloco.bandit.selector.BlockSchedule`'s, as in simulation.

Each control tick is a pipeline of steps, one method each: state (the new ``rt/lowstate``
through the safety layer), command, velocity and policy (while the safety layer runs),
safety (the command sent and recorded).
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from riskloco.deploy import sdk
from riskloco.deploy.estimator import EstimatorConfig, VelocityEstimator
from riskloco.deploy.operator import JoystickCommand, Keyboard, RemoteInput
from riskloco.deploy.robot import OnnxPolicy, PolicyController, RobotState
from riskloco.deploy.safety import SDK_HOME_POS, EventLog, SafetyConfig, SafetyLayer, tilt_from_quat

if TYPE_CHECKING:
    from riskloco.bandit.selector import BlockSchedule

__all__ = [
    "DeployConfig",
    "DeployRefused",
    "LoadedPolicy",
    "load_deploy_policy",
    "go2_policy_sizes",
    "JoystickCommand",
    "HardwareReward",
    "RobotSignals",
    "RobotFrame",
    "Deployer",
    "projected_gravity",
    "sport_velocity_body",
    "KEY_BITS",
    "VELOCITY_SOURCES",
    "STOP_SIGNALS",
    "OK_OUTCOMES",
]

VELOCITY_SOURCES = ("estimator", "sport", "auto")
"""Where the observation's base linear velocity comes from (see the module docstring)."""

KEY_BITS = sdk.REMOTE_KEYS
"""Bits of the remote's key field (:data:`riskloco.deploy.sdk.REMOTE_KEYS`)."""

STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGTSTP")
"""Signals that put the motors in damping (held for ``damping_hold_s``), then end the run."""

OK_OUTCOMES = ("end_of_run", "remote_stop", "keyboard_stop", "aborted", "dry_run")
"""Outcomes the CLI exits 0 for (the others: 1, or 130 for a signal)."""


class DeployRefused(RuntimeError):
    """A check before anything moved failed; nothing was sent."""


# ------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class DeployConfig:
    """How ``riskloco deploy`` runs (the policy's gains come from the policy file)."""

    interface: str = "lo"
    """Network interface wired to the robot (e.g. eth0 / enp3s0 on 192.168.123.x; lo for the
    sim bridge)."""
    domain_id: int = 0
    """DDS domain id (the Go2 uses 0)."""
    rate_hz: float = 50.0
    """Control rate (the training's: 50 Hz)."""
    duration_s: float | None = None
    """Run the policy this long after the ramp and the stand, then damp (None: until a stop).
    With ``dry_run``: how long to print the state (None: until a stop)."""
    command: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Velocity command (vx m/s, vy m/s, yaw rate rad/s) when the joystick is not used."""
    joystick: bool = False
    """Take the command from the remote's sticks instead of ``command`` (its keys are read
    either way: START and A are the go, B is damping)."""
    joystick_max: tuple[float, float, float] = (1.0, 0.5, 1.0)
    """Command at full stick deflection (vx, vy, yaw rate)."""
    sport_velocity_frame: str = "world"
    """Frame of rt/sportmodestate's velocity: world (rotated into the base frame) or body."""
    velocity_source: str = "estimator"
    """Base linear velocity from: estimator (IMU + leg kinematics from rt/lowstate,
    riskloco.deploy.estimator), sport (rt/sportmodestate, which a released Go2 does not
    publish; damping when it stops) or auto (sport while it arrives, else the estimator)."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    """The base-velocity estimator's parameters."""
    stand_s: float = 1.0
    """Hold the home pose at least this long after the ramp before the policy starts (s)."""
    connect_timeout_s: float = 10.0
    """Give up (sending nothing) when no rt/lowstate arrived within this time (s)."""
    damping_hold_s: float = 1.0
    """After damping starts, keep sending the damping command this long, then exit (s)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """The safety layer's limits."""
    log: str | None = None
    """Append the event log (JSON lines) to this file."""
    record: str | None = None
    """Write a per-tick record (.npz: times, latency, observation, action, command) here."""
    rt_priority: int = 0
    """Run under SCHED_RR at this priority (1..99, needs root or CAP_SYS_NICE; 0: off)."""
    yes: bool = False
    """Skip the operator's two goes (tests, scripted rehearsals); the stops stay."""
    keyboard: bool = True
    """Read the operator's keys from standard input (Enter: go; any other key: stop)."""
    mode_check: bool = True
    """Ask the motion switcher that no built-in controller owns the motors (False: only for
    firmware without the motion-switcher service; the operator vouches for it)."""
    release_sport_mode: bool = False
    """Release a built-in controller that owns the motors (StandDown, then ReleaseMode)."""
    mode_timeout_s: float = 3.0
    """Wait this long for the motion switcher's answer (s)."""
    release_timeout_s: float = 15.0
    """Give up releasing the sport mode after this long (s)."""
    source_timeout_s: float = 1.0
    """The velocity source must deliver within this time after the first state (s)."""
    dry_run: bool = False
    """Every check, then the state lines until ``duration_s`` or a stop: nothing is sent."""
    status_every_s: float = 2.0
    """A ``state`` line this often while waiting for a go and in a dry run (s)."""

    def __post_init__(self) -> None:
        if not 10.0 <= self.rate_hz <= 500.0:
            raise ValueError(f"rate_hz must lie in [10, 500], got {self.rate_hz}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0 (or None), got {self.duration_s}")
        if len(self.command) != 3 or not all(math.isfinite(c) for c in self.command):
            raise ValueError(
                f"command must be 3 finite numbers (vx, vy, yaw rate), got {self.command}"
            )
        if any(abs(c) > m for c, m in zip(self.command, (1.5, 1.0, 2.0))):
            raise ValueError(
                f"command {self.command} outside the allowed |vx| <= 1.5, |vy| <= 1, |yaw| <= 2"
            )
        if self.sport_velocity_frame not in ("world", "body"):
            raise ValueError(
                f"sport_velocity_frame must be world or body, got {self.sport_velocity_frame!r}"
            )
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(
                f"velocity_source must be one of {', '.join(VELOCITY_SOURCES)}, got "
                f"{self.velocity_source!r}"
            )
        if self.stand_s < 0 or self.damping_hold_s < 0 or self.connect_timeout_s <= 0:
            raise ValueError("stand_s and damping_hold_s must be >= 0, connect_timeout_s > 0")
        if not (
            self.mode_timeout_s > 0
            and self.release_timeout_s > 0
            and self.source_timeout_s > 0
            and self.status_every_s > 0
        ):
            raise ValueError(
                "mode_timeout_s, release_timeout_s, source_timeout_s, status_every_s must be > 0"
            )
        if self.release_sport_mode and not self.mode_check:
            raise ValueError("release_sport_mode needs the mode check (drop --skip-mode-check)")


# ------------------------------------------------------------------------------ policies


@dataclass
class LoadedPolicy:
    """A policy with what deploying it needs."""

    policy: Any  # obs[1, num_obs] float32 -> actions[1, num_actions] (go2_policy_sizes)
    name: str
    kp: float
    kd: float
    action_scale: float
    clip_actions: float


def go2_policy_sizes() -> tuple[str, int, int]:
    """``(env_id, num_obs, num_actions)`` the Go2 env declares
    (:class:`riskloco.envs.velocity.VelocityEnv`): what a deployed policy must map."""
    from riskloco.envs import GO2_ENV_ID
    from riskloco.envs.velocity import VelocityEnv

    return GO2_ENV_ID, int(VelocityEnv.num_obs), int(VelocityEnv.num_actions)


def load_deploy_policy(
    path: str | Path,
    kp: float | None = None,
    kd: float | None = None,
    action_scale: float | None = None,
) -> LoadedPolicy:
    """A checkpoint (``.pt``: gains, action scale and clip from its training config) or an
    exported ONNX file (``.onnx``: the training defaults kp 25, kd 0.5, scale 0.25 unless
    given). Raises ValueError for a missing file, another suffix, or a policy that does not
    fit the Go2 env (:func:`riskloco.rl.checkpoint.check_policy_fits` with
    :func:`go2_policy_sizes`)."""
    from riskloco.rl.checkpoint import split_alpha_spec

    text, alpha = split_alpha_spec(path)
    p = Path(text)
    if not p.is_file():
        raise ValueError(f"policy file not found: {p}")
    suffix = p.suffix.lower()
    if suffix == ".onnx":
        if alpha is not None:
            raise ValueError(
                f"{path}: @ALPHA binds a .pt checkpoint's risk level, not an ONNX file's"
            )
        pol, d, name = _load_onnx(p)
    elif suffix == ".pt":
        pol, d, name = _load_checkpoint(p, alpha)
    else:
        raise ValueError(f"policy must be an .onnx or .pt file, got {p.name!r}")
    if kp is not None:
        d["kp"] = float(kp)
    if kd is not None:
        d["kd"] = float(kd)
    if action_scale is not None:
        d["action_scale"] = float(action_scale)
    if not (0 < d["kp"] <= 100 and 0 <= d["kd"] <= 10 and 0 < d["action_scale"] <= 1):
        raise ValueError(
            f"gains kp={d['kp']}, kd={d['kd']}, action_scale={d['action_scale']} outside "
            "0 < kp <= 100, 0 <= kd <= 10, 0 < action_scale <= 1"
        )
    return LoadedPolicy(pol, name, **d)


def _load_onnx(p: Path) -> tuple[Any, dict[str, float], str]:
    """An exported policy, its sizes read from the ONNX graph's input and output shapes."""
    from riskloco.rl.checkpoint import check_policy_fits

    pol = OnnxPolicy(p)
    shape = pol.session.get_inputs()[0].shape
    out = pol.session.get_outputs()[0].shape
    spec = {"num_obs": shape[-1], "num_actions": out[-1]}
    check_policy_fits(spec, p, *go2_policy_sizes(), command="deploy", kind="ONNX policy")
    d = {"kp": 25.0, "kd": 0.5, "action_scale": 0.25, "clip_actions": 100.0}
    return pol, d, p.stem


def _load_checkpoint(p: Path, alpha: float | None = None) -> tuple[Any, dict[str, float], str]:
    """A checkpoint's policy (an alpha-conditioned one at ``alpha``), with the gains, action
    scale and clip of its training env."""
    from riskloco.rl.checkpoint import check_policy_fits, load_policy

    pol = load_policy(p, alpha)
    check_policy_fits(pol, p, *go2_policy_sizes(), command="deploy")
    ec = pol.env_spec.get("env_config") or {}
    sim = ec.get("sim") or {}
    d = {
        "kp": float(sim.get("kp", 25.0)),
        "kd": float(sim.get("kd", 0.5)),
        "action_scale": float(ec.get("action_scale", 0.25)),
        "clip_actions": float(ec.get("clip_actions", 100.0)),
    }
    return pol, d, pol.name or p.stem


# ------------------------------------------------------------------------------ state


def projected_gravity(quat: np.ndarray) -> np.ndarray:
    """Unit gravity in the base frame, R(q)^T (0, 0, -1), for a (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(quat, np.float64) / np.linalg.norm(quat)
    return np.array([-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y))])


def sport_velocity_body(msg: Any, frame: str = "world") -> np.ndarray:
    """``SportModeState_.velocity`` in the base frame: rotated by R(q)^T with the message's
    own IMU quaternion when it is a world-frame velocity."""
    v = np.asarray(msg.velocity, np.float64)
    if frame == "body":
        return v
    w, x, y, z = np.asarray(msg.imu_state.quaternion, np.float64)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return R.T @ v


@dataclass(frozen=True)
class RobotFrame:
    """The part of :class:`riskloco.sim.SimFrame` the reward terms read, from the robot's
    signals (one world: ``[1, ...]`` float64 tensors): ``base_lin_vel_b[1,3]`` (the velocity
    source), ``base_ang_vel_b[1,3]`` (the IMU gyro), ``projected_gravity_b[1,3]`` (from the
    IMU quaternion), ``joint_torque_sq[1,12]`` (the motors' ``tau_est`` squared)."""

    base_lin_vel_b: Any
    base_ang_vel_b: Any
    projected_gravity_b: Any
    joint_torque_sq: Any


@dataclass(frozen=True)
class RobotSignals:
    """One control step of a robot as the env's reward terms
    (:mod:`riskloco.envs.mdp.rewards`) see an env: the attributes of
    :class:`riskloco.envs.velocity.VelocityEnv` they read that a Go2 can measure, for one
    world. ``commands[1,3]``, ``actions[1,12]`` (the policy's last action),
    ``last_actions[1,12]`` (the one before), ``frame`` (:class:`RobotFrame`). What the robot
    cannot measure (``joint_acc``, ``feet_first_contact``, ``feet_last_air_time``) is
    absent, so a term that reads it fails loudly instead of scoring a made-up value."""

    commands: Any
    actions: Any
    last_actions: Any
    frame: RobotFrame

    @classmethod
    def from_robot(
        cls,
        cmd: np.ndarray,
        v_b: np.ndarray,
        gyro: np.ndarray,
        grav: np.ndarray,
        action: np.ndarray,
        last_action: np.ndarray,
        tau_est: np.ndarray,
    ) -> RobotSignals:
        """From the deploy loop's numpy signals: the command (vx, vy, yaw rate), the base
        velocity [3], gyro [3], projected gravity [3], the action and the one before [12],
        the motors' torque estimate [12]."""
        import torch

        def row(x: Any) -> Any:
            return torch.as_tensor(np.asarray(x, np.float64).reshape(1, -1))

        tau = np.asarray(tau_est, np.float64)
        frame = RobotFrame(row(v_b), row(gyro), row(grav), row(tau**2))
        return cls(row(cmd), row(action), row(last_action), frame)


class HardwareReward:
    """The training reward scored on the robot: the env's own reward terms
    (:func:`riskloco.envs.mdp.terms.reward_terms` of a
    :class:`riskloco.envs.config.RewardsConfig`, their functions, weights and parameters) fed
    :class:`RobotSignals`, per control step, ``sum_k weight_k * term_k * dt``, clipped at
    >= 0 when the config says so (as in training).

    Every declared term is in one of two explicit lists, and a term in neither refuses the
    construction (a new env term must be placed):

    * :data:`SIGNALS`: scored, and the robot signal behind each;
    * :data:`LEFT_OUT`: not scored, and why (the difference from the training reward).
    """

    SIGNALS: dict[str, str] = {
        "track_lin_vel_xy": "the velocity source's v_b (xy) against the command",
        "track_ang_vel_z": "the IMU gyro (z) against the command's yaw rate",
        "ang_vel_xy_l2": "the IMU gyro (xy)",
        "flat_orientation_l2": "the projected gravity from the IMU quaternion (xy)",
        "action_rate_l2": "the policy's last two actions",
        "joint_torques_l2": "the motors' tau_est at the tick (training: the mean over the "
        "physics substeps of the simulated torque squared)",
    }
    """Terms scored on the robot -> the signal they read (in the order they are summed)."""

    LEFT_OUT: dict[str, str] = {
        "lin_vel_z_l2": "the on-board estimate's vertical velocity is not trusted",
        "joint_acc_l2": "50 Hz differences of joint velocity are noise",
        "feet_air_time": "touchdowns would need a calibrated foot-force threshold",
    }
    """Terms the robot cannot score -> why."""

    TERMS = tuple(SIGNALS)

    def __init__(self, dt: float, rewards: Any = None):
        from riskloco.envs.config import RewardsConfig
        from riskloco.envs.mdp.terms import reward_terms

        self.cfg = rewards or RewardsConfig()
        self.dt = float(dt)
        declared = {t.name: t for t in reward_terms(self.cfg)}
        unplaced = set(declared) - set(self.SIGNALS) - set(self.LEFT_OUT)
        unknown = (set(self.SIGNALS) | set(self.LEFT_OUT)) - set(declared)
        if unplaced or unknown:
            raise ValueError(
                f"HardwareReward's term lists do not match {type(self.cfg).__name__}: "
                f"declared but in neither SIGNALS nor LEFT_OUT: {sorted(unplaced)}; listed but "
                f"not declared: {sorted(unknown)}"
            )
        self.term = {k: declared[k] for k in self.TERMS}
        self.w = {k: t.weight for k, t in self.term.items()}

    def terms(
        self,
        cmd: np.ndarray,
        v_b: np.ndarray,
        gyro: np.ndarray,
        grav: np.ndarray,
        action: np.ndarray,
        last_action: np.ndarray,
        tau_est: np.ndarray,
    ) -> dict[str, float]:
        """Each scored term's unweighted value for one step (the signals as
        :meth:`RobotSignals.from_robot` takes them)."""
        env = RobotSignals.from_robot(cmd, v_b, gyro, grav, action, last_action, tau_est)
        return {k: float(t.func(env, **t.params)[0]) for k, t in self.term.items()}

    def __call__(self, **signals: np.ndarray) -> float:
        """The step's reward: the weighted sum of :meth:`terms` times ``dt``."""
        t = self.terms(**signals)
        r = sum(self.w[k] * v for k, v in t.items()) * self.dt
        return max(r, 0.0) if self.cfg.clip_negative_total else r


# ------------------------------------------------------------------------------ loop


def _quiet_runtime() -> None:
    """One intra-op thread for the (tiny) policy and no garbage-collector pauses from the
    objects made at start-up: a 50 Hz loop on a busy 2-core machine measured 35 ms stalls
    with torch's default thread pool. Torch is not imported for it (an ONNX policy runs
    without torch; its session has one thread already)."""
    import gc
    import sys

    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)
    gc.collect()
    gc.freeze()


class _Stop(KeyboardInterrupt):
    """A stop signal (:data:`STOP_SIGNALS`): damping, then the run ends (exit 128 + the
    signal's number: 130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self, name: str):
        super().__init__(name)
        self.name = name


@dataclass
class _Tick:
    """One control tick, filled in by the loop's steps in turn: the state's time and arrival
    and the state (:meth:`Deployer._state_step`), the command, the velocities, the policy's
    observation, action and joint targets."""

    now: float
    arrival: float
    state: Any  # sdk.Go2State
    command: np.ndarray | None = None
    v_est: np.ndarray | None = None
    v_sport: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    target: np.ndarray | None = None
    action: np.ndarray | None = None
    obs_row: np.ndarray | None = None


_STOP = "stop"
"""A loop step's answer: damping began (its first command sent); the loop ends."""
_AGAIN = "again"
"""A loop step's answer: no new state yet (the watchdog not tripped); wait again."""
_SKIP = "skip"
"""A loop step's answer: the safety layer refused the state; the next tick."""


class Deployer:
    """Runs :class:`DeployConfig` with one policy, or a family under a bandit."""

    def __init__(
        self,
        cfg: DeployConfig,
        policies: list[LoadedPolicy],
        select: str | None = None,
        block_steps: int = 250,
        events: EventLog | None = None,
    ):
        if not policies:
            raise ValueError("no policy given")
        if len(policies) > 1 and select is None:
            raise ValueError("several policies need --select (e.g. eb-ucb)")
        p0 = policies[0]
        for p in policies[1:]:
            if (p.kp, p.kd, p.action_scale) != (p0.kp, p0.kd, p0.action_scale):
                raise ValueError(
                    f"policies of one family must share gains and action scale: {p0.name} has "
                    f"kp={p0.kp}, kd={p0.kd}, scale={p0.action_scale}; {p.name} has kp={p.kp}, "
                    f"kd={p.kd}, scale={p.action_scale}"
                )
        self.bandit = None
        self.schedule: BlockSchedule | None = None
        if select is not None:
            from riskloco import bandit as bandit_mod
            from riskloco.bandit.selector import BlockSchedule, check_block_steps

            check_block_steps(block_steps)
            self.bandit = bandit_mod.make(select, len(policies))
            self.schedule = BlockSchedule(self.bandit, block_steps)
            self.select_name = select
        self.cfg = cfg
        self.policies = policies
        self.controllers = [
            PolicyController(p.policy, p.action_scale, p.clip_actions) for p in policies
        ]
        self.events = events or EventLog(cfg.log)
        self.safety = SafetyLayer(p0.kp, p0.kd, cfg.safety, self.events)
        self.period = 1.0 / cfg.rate_hz
        self.block_steps = int(block_steps)
        _, self.num_obs, self.num_actions = go2_policy_sizes()
        self.reward = HardwareReward(self.period)
        self.joystick = JoystickCommand(cfg.joystick_max) if cfg.joystick else None
        self.remote = RemoteInput()
        self.keyboard: Keyboard | None = None
        self.arm = 0
        self.blocks: list[dict[str, Any]] = []
        self._rows: list[dict[str, Any]] = []
        self.latencies: list[float] = []
        self.send_times: list[float] = []
        self.policy_started_at: float | None = None
        self.part = None
        self.low: Any = None
        self.estimator = VelocityEstimator(cfg.estimator)
        self._est_arrival: float | None = None
        self._est_rejected = 0
        self._est_time, self._est_calls, self._est_max = 0.0, 0, 0.0
        self.remote_errors = 0
        self.source: str | None = None  # the velocity source in use while the policy runs
        self.source_switches = 0
        self.outcome: str | None = None
        self.mode: dict[str, Any] | None = None  # what the motion switcher said
        self.hold_s = 0.0
        self._signal: tuple[str, float] | None = None
        self._late_signals: list[tuple[str, float]] = []
        self._holding = False
        self._fed_seq = -1
        self._last_state: Any = None
        self._next_status = float("-inf")
        self._policy_go_by: str | None = None
        self._stand_end: float | None = None  # when the stand may end (set as it begins)
        self._walk_end: float | None = None  # when the policy's run ends (duration_s)
        self._prev_action = np.zeros(self.num_actions, np.float32)  # the action before

    # ------------------------------------------------------------------ DDS

    def _connect(self) -> None:
        dds_ = sdk.require()
        self.part = sdk.Participant(self.cfg.domain_id, self.cfg.interface)
        self.low = self.part.reader(sdk.TOPIC_LOWSTATE, dds_.LowState_, self._on_lowstate)
        self.sport = self.part.reader(sdk.TOPIC_SPORTSTATE, dds_.SportModeState_)
        self.joy = self.part.reader(
            sdk.TOPIC_JOYSTICK, dds_.WirelessController_, self._on_wirelesscontroller
        )
        self.pub = self.part.writer(sdk.TOPIC_LOWCMD, dds_.LowCmd_)
        self.msg = sdk.new_lowcmd()

    def _on_lowstate(self, samples: list, arrival: float) -> None:
        """The reader thread, on every batch of rt/lowstate samples: the remote's bytes, then
        the estimator."""
        for msg in samples:
            try:
                self.remote.on_lowstate(msg.wireless_remote, arrival)
            except (ValueError, TypeError):
                self.remote_errors += 1
        self._estimate(samples, arrival)

    def _on_wirelesscontroller(self, samples: list, arrival: float) -> None:
        for msg in samples:
            self.remote.on_topic(msg, arrival)

    def _estimate(self, samples: list, arrival: float) -> None:
        """The estimator on every rt/lowstate sample (the reader thread calls this before the
        newest sample is handed out). A batch of n samples taken at once is spread evenly
        over the time since the previous batch (the samples carry no time the estimator can
        rely on: ``tick``'s unit differs between firmwares)."""
        t0 = time.perf_counter()
        prev = self._est_arrival
        n = len(samples)
        for i, msg in enumerate(samples):
            t = arrival if prev is None else prev + (arrival - prev) * (i + 1) / n
            st = sdk.lowstate_to_state(msg, t)
            if not (st.is_valid()[0] and np.all(np.isfinite(st.accel))):
                self._est_rejected += 1
                continue
            self.estimator.update_state(st)
        self._est_arrival = arrival
        spent = time.perf_counter() - t0
        self._est_time += spent
        self._est_calls += 1
        self._est_max = max(self._est_max, spent)

    def _velocity(self, now: float) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """``(v_b for the policy or None after damping, estimator's v_b, sport-mode v_b or
        NaN)`` under ``velocity_source``; logs a change of source."""
        cfg = self.cfg
        sm, st, _ = self.sport.latest()
        fresh = sm is not None and now - st <= cfg.safety.watchdog_s
        v_sport = sport_velocity_body(sm, cfg.sport_velocity_frame) if fresh else np.full(3, np.nan)
        v_est = self.estimator.velocity_b()
        src = cfg.velocity_source
        if src == "auto":
            src = "sport" if fresh else "estimator"
        if src == "sport" and not fresh:
            self.safety.damp(
                now,
                "watchdog",
                topic=sdk.TOPIC_SPORTSTATE,
                state_age_s=now - st,
                limit_s=cfg.safety.watchdog_s,
                hint="no sport-mode state: --velocity-source estimator (the default) or auto "
                "uses the project's IMU + leg-kinematics estimate",
            )
            return None, v_est, v_sport
        if src == "estimator":
            bad = self.low.hook_error
            if bad is None and not np.all(np.isfinite(v_est)):
                bad = f"non-finite estimate {v_est.tolist()}"
            if bad is not None:
                self.safety.damp(now, "estimator", error=bad)
                return None, v_est, v_sport
        if src != self.source:
            if cfg.velocity_source == "auto":
                reason = (
                    f"{sdk.TOPIC_SPORTSTATE} arrives"
                    if fresh
                    else (
                        f"no {sdk.TOPIC_SPORTSTATE} yet"
                        if sm is None
                        else f"{sdk.TOPIC_SPORTSTATE} is {1e3 * (now - st):.0f} ms old"
                    )
                )
            else:
                reason = f"--velocity-source {src}"
            if self.source is not None:
                self.source_switches += 1
            self.events(
                "velocity_source", source=src, previous=self.source, reason=reason,
                estimator_updates=self.estimator.updates,
            )  # fmt: skip
            self.source = src
        return (v_sport if src == "sport" else v_est), v_est, v_sport

    def _send(self, cmd: Any) -> float:
        sdk.fill_lowcmd(self.msg, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        self.pub.write(self.msg)
        t = time.perf_counter()
        self.send_times.append(t)
        return t

    # ------------------------------------------------------------------ run

    def run(self) -> dict[str, Any]:
        """Connect, wait for the first state, check the motion switcher and the velocity
        source, wait for the operator's go, ramp, stand, run the policy; damping held on any
        stop once anything was sent. Returns a summary. A failed check raises
        :class:`DeployRefused`; after damping an exception is re-raised, and a stop signal
        raises KeyboardInterrupt (the CLI exits 130)."""
        self._announce()
        _quiet_runtime()
        self.events("scheduler", policy=sdk.set_realtime_priority(self.cfg.rt_priority))
        error = self._run_guarded()
        return self._finish(error)

    def _announce(self) -> None:
        """The ``start`` event (the config and the policies), and a warning for ``yes`` on
        a robot's interface."""
        cfg = self.cfg
        self.events(
            "start",
            interface=cfg.interface,
            domain_id=cfg.domain_id,
            policies=[p.name for p in self.policies],
            kp=self.policies[0].kp,
            kd=self.policies[0].kd,
            action_scale=self.policies[0].action_scale,
            config=asdict(cfg),
        )
        if cfg.yes and not cfg.dry_run and cfg.interface != "lo":
            self.events(
                "warning",
                message="--yes on a robot's interface: the ramp and the policy start without "
                "the operator's go; the stops (remote B, any key, Ctrl-C) stay",
            )

    def _run_guarded(self) -> BaseException | None:
        """The run's phases under the stop signals; any way out damps (if anything was sent)
        and holds the damping. Returns the error that ended the run (None: none)."""
        cfg = self.cfg
        old: dict[int, Any] = {}
        error: BaseException | None = None
        try:
            old = self._install_signals()
            self.keyboard = Keyboard(cfg.keyboard)
            self._connect()
            self._wait_first_state()
            self._check_motion_switcher()
            self._check_velocity_source()
            if cfg.dry_run:
                self._dry_run()
            elif self._wait_go():
                self._loop()
        except _Stop as e:
            self.outcome = "interrupt"
            now = time.perf_counter()
            if self.safety.sent_anything:
                self.safety.damp(now, "interrupt", signal=e.name)
            else:
                self.events("interrupt", signal=e.name, sent="nothing")
            error = e
        except DeployRefused as e:
            self.outcome = "refused"
            self.events("refused", reason=str(e))
            error = e
        except Exception as e:  # noqa: BLE001  (any failure: damp first, then report it)
            self.outcome = "exception"
            msg = f"{type(e).__name__}: {e}"
            if self.safety.sent_anything:
                self.safety.damp(time.perf_counter(), "exception", error=msg)
            else:
                self.events("exception", error=msg, sent="nothing")
            error = e
        finally:
            self._holding = True  # from here on a signal is logged, never raised
            try:
                self._hold_damping()
            except BaseException as e:  # noqa: BLE001
                self.events("exception", error=f"while damping: {type(e).__name__}: {e}")
            for sig, handler in old.items():
                signal.signal(sig, handler)
            if self.keyboard is not None:
                self.keyboard.close()
        return error

    def _finish(self, error: BaseException | None) -> dict[str, Any]:
        """The signals ignored during the hold, the summary (``stop`` event), the record,
        the DDS participant closed; then ``error`` raised, or the summary returned."""
        for name, t in self._late_signals:
            self.events(
                "signal_ignored", signal=name, mono_at=t,
                reason="a stop was already under way; the damping hold ran in full",
            )  # fmt: skip
        if self.outcome is None:
            self.outcome = self.safety.damping_reason
        summary = self.summary()
        self.events("stop", **{k: v for k, v in summary.items() if k != "blocks"})
        self._write_record()
        self.events.close()
        if self.part is not None:
            self.part.close()
        if isinstance(error, _Stop):
            done = (
                f"damping sent and held {self.hold_s:.1f} s"
                if self.safety.sent_anything
                else "nothing was sent"
            )
            stop = KeyboardInterrupt(f"{error.name}: {done}")
            stop.signum = int(getattr(signal, error.name, signal.SIGINT))  # type: ignore[attr-defined]
            raise stop  # the CLI exits 128 + the signal's number
        if error is not None:
            raise error
        return summary

    def _install_signals(self) -> dict[int, Any]:
        old: dict[int, Any] = {}
        for name in STOP_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            try:
                old[sig] = signal.signal(sig, self._on_signal)
            except (ValueError, OSError):  # not the main thread
                break
        return old

    def _on_signal(self, signum: int, _frame: Any) -> None:
        """The first stop signal raises :class:`_Stop` (damping follows); any later one, or
        one during the damping hold, is only noted."""
        name = signal.Signals(signum).name
        if self._signal is None and not self._holding:
            self._signal = (name, time.perf_counter())
            raise _Stop(name)
        self._late_signals.append((name, time.perf_counter()))

    def _hold_damping(self) -> None:
        """Send the damping command for ``damping_hold_s`` at the control rate (nothing if
        nothing was ever sent)."""
        if self.part is None or not self.safety.sent_anything:
            return
        self.safety.damp(time.perf_counter(), "stop")
        t0 = time.perf_counter()
        end = t0 + self.cfg.damping_hold_s
        n = 0
        while True:
            self._send(self.safety.command(time.perf_counter()))
            n += 1
            if time.perf_counter() >= end:
                break
            time.sleep(self.period)
        self.hold_s = time.perf_counter() - t0
        self.events("damping_held", seconds=self.hold_s, commands=n)

    # ------------------------------------------------------------------ before the ramp

    def _wait_first_state(self) -> None:
        t0 = time.perf_counter()
        nxt = t0 + 2.0
        while True:
            if self.low.wait_newer(0, min(nxt, t0 + self.cfg.connect_timeout_s)):
                self._feed_safety(time.perf_counter())
                return
            now = time.perf_counter()
            if now >= t0 + self.cfg.connect_timeout_s:
                raise DeployRefused(
                    f"no {sdk.TOPIC_LOWSTATE} on interface {self.cfg.interface!r}, domain "
                    f"{self.cfg.domain_id} within {self.cfg.connect_timeout_s:g} s (nothing was "
                    "sent): check the cable and the PC's address (192.168.123.x), the interface "
                    "name, and that the robot (or `riskloco sim-bridge`) runs on this domain"
                )
            self.events("waiting", topic=sdk.TOPIC_LOWSTATE, waited_s=now - t0)
            nxt = now + 2.0

    def _check_motion_switcher(self) -> None:
        """No built-in controller may own the motors (the motion switcher's CheckMode);
        ``release_sport_mode`` releases one as Unitree's examples do."""
        cfg = self.cfg
        if not cfg.mode_check:
            self.mode = {"checked": False}
            self.events(
                "motion_switcher", checked=False,
                warning="--skip-mode-check: the operator vouches that the sport mode is off",
            )  # fmt: skip
            return
        ms = sdk.MotionSwitcher(self.part)
        try:
            form, name = ms.check_mode(cfg.mode_timeout_s)
        except sdk.RpcTimeout as e:
            raise DeployRefused(
                f"{e}: cannot tell whether the Go2's sport mode is released (nothing was sent). "
                "The motion switcher runs on Go2 firmware 1.1 and later; on firmware without it, "
                "release the sport mode with the Unitree app and pass --skip-mode-check"
            ) from e
        self.mode = {"checked": True, "form": form, "name": name, "released_by_deploy": False}
        self.events("motion_switcher", form=form, name=name, released=not name)
        if not name:
            return
        if not cfg.release_sport_mode:
            raise DeployRefused(
                f"the Go2's built-in controller {name!r} owns the motors (motion switcher "
                "CheckMode): the policy and it would both drive them. Release it: add "
                "--release-sport-mode (StandDown, then ReleaseMode, as Unitree's examples do), "
                "or switch it off in the Unitree app; nothing was sent"
            )
        t0 = time.perf_counter()
        self.events(
            "sport_mode_release", mode=name,
            how="StandDown (sport service), then ReleaseMode, until CheckMode names no mode",
        )  # fmt: skip
        attempt = 0
        now_name = name
        while True:
            attempt += 1
            try:
                sd: Any = ms.stand_down(timeout=1.0)
            except sdk.RpcTimeout:
                sd = "no answer"
            try:
                rel: Any = ms.release_mode(cfg.mode_timeout_s)
            except sdk.RpcTimeout:
                rel = "no answer"
            poll_end = time.perf_counter() + 2.0
            while True:
                time.sleep(0.25)
                _, now_name = ms.check_mode(cfg.mode_timeout_s)
                if not now_name or time.perf_counter() >= poll_end:
                    break
            self.events(
                "sport_mode_release", attempt=attempt, stand_down=sd, release_mode=rel,
                mode_now=now_name,
            )  # fmt: skip
            if not now_name:
                self.mode.update(name="", released_by_deploy=True, was=name)
                self.events(
                    "sport_mode_released", was=name, seconds=time.perf_counter() - t0,
                    message=f"released the sport mode {name!r}: CheckMode names no mode",
                )  # fmt: skip
                return
            if time.perf_counter() - t0 > cfg.release_timeout_s:
                raise DeployRefused(
                    f"the sport mode is still {now_name!r} after {attempt} StandDown + "
                    f"ReleaseMode attempts in {cfg.release_timeout_s:g} s; release it with the "
                    "Unitree app; nothing was sent"
                )

    def _check_velocity_source(self) -> None:
        """The velocity source must deliver before anything moves."""
        cfg = self.cfg
        src = cfg.velocity_source
        end = time.perf_counter() + cfg.source_timeout_s
        while True:
            now = time.perf_counter()
            v_est = self.estimator.velocity_b()
            est_ok = (
                self.estimator.updates >= 20
                and bool(np.all(np.isfinite(v_est)))
                and self.low.hook_error is None
            )
            sm, st, _ = self.sport.latest()
            sport_ok = sm is not None and now - st <= max(cfg.safety.watchdog_s, 0.1)
            if (src == "sport" and sport_ok) or (src != "sport" and est_ok):
                break
            if now >= end:
                if src == "sport":
                    raise DeployRefused(
                        f"--velocity-source sport: no {sdk.TOPIC_SPORTSTATE} within "
                        f"{cfg.source_timeout_s:g} s (a Go2 whose sport mode is released does not "
                        "publish it): use --velocity-source estimator (the default) or auto; "
                        "nothing was sent"
                    )
                raise DeployRefused(
                    f"the estimator has no valid estimate after {cfg.source_timeout_s:g} s "
                    f"({self.estimator.updates} updates, {self._est_rejected} states rejected, "
                    f"error: {self.low.hook_error}); nothing was sent"
                )
            time.sleep(0.01)
        self.events(
            "velocity_source_check",
            source=src,
            estimator_updates=self.estimator.updates,
            v_est=self.estimator.velocity_b(),
            sportmodestate="arrives" if sport_ok else "absent",
        )

    def _feed_safety(self, now: float) -> Any:
        """The newest rt/lowstate sample to the safety layer (once each); returns it as a
        :class:`~riskloco.deploy.sdk.Go2State` (None before any)."""
        msg, arrival, seq = self.low.latest()
        if msg is None:
            return None
        if seq != self._fed_seq:
            self._fed_seq = seq
            self._last_state = sdk.lowstate_to_state(msg, arrival)
            self.safety.observe(now, self._last_state)
        return self._last_state

    def _stop_request(self) -> str | None:
        """Who asked to stop (the remote's B, a key), or None."""
        if self.remote.stop.is_set():
            return self.remote.stop_source or "remote B"
        if self.keyboard is not None and self.keyboard.stop.is_set():
            return f"key {self.keyboard.stop_key}"
        return None

    def _check_stop(self, now: float) -> bool:
        """Damping (and its first command) when the operator asked to stop during the ramp or
        the run; True if so."""
        who = self._stop_request()
        if who is None or self.safety.state not in ("ramp", "running"):
            return False
        reason = "remote_stop" if who.endswith("B") else "keyboard_stop"
        self.safety.damp(now, reason, by=who)
        self._send(self.safety.command(now))
        return True

    def _status(self, now: float, phase: str) -> None:
        """A ``state`` line every ``status_every_s`` (what the first-run checks look at)."""
        if now < self._next_status:
            return
        self._next_status = now + self.cfg.status_every_s
        st = self._last_state if self._fed_seq >= 0 else None
        if st is None:
            return
        w, x, y, z = np.asarray(st.quat, np.float64) / np.linalg.norm(st.quat)
        roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        sm, smt, _ = self.sport.latest()
        self.events(
            "state",
            phase=phase,
            q=np.round(st.q, 2),
            roll_deg=round(roll, 1),
            pitch_deg=round(pitch, 1),
            tilt_deg=round(math.degrees(tilt_from_quat(st.quat)), 1),
            foot_force=st.foot_force,
            v_est=np.round(self.estimator.velocity_b(), 3),
            lowstate=self.low.rate_stats(),
            sportmodestate="absent" if sm is None else f"{1e3 * (now - smt):.0f} ms old",
            remote=self.remote.describe(),
        )

    def _check_state_flows(self, now: float) -> None:
        age = now - self.low.latest()[1]
        if age > self.cfg.connect_timeout_s:
            raise RuntimeError(
                f"{sdk.TOPIC_LOWSTATE} stopped {age:.1f} s ago while waiting (nothing was sent)"
            )

    def _wait_go(self) -> bool:
        """The operator's go before the ramp (the remote's START or Enter; ``yes`` skips it);
        then the ramp starts. False when the operator aborted (B or another key: nothing was
        sent)."""
        cfg = self.cfg
        kb = self.keyboard.mode if self.keyboard is not None else "off"
        self.events(
            "waiting_for_go",
            phase="ramp",
            prompt=f"press START on the remote or Enter here to start the {cfg.safety.ramp_s:g} s "
            "ramp to the home pose (B or any other key: abort, nothing is sent)",
            keyboard=kb,
            remote=self.remote.describe(),
        )
        if cfg.yes:
            self.events("go", phase="ramp", by="--yes")
        else:
            seen = self.remote.describe()
            if (self.keyboard is None or not self.keyboard.available) and (
                seen["lowstate_bytes"] == "all zero" and not seen["wirelesscontroller_samples"]
            ):
                self.events(
                    "warning",
                    message="no keyboard and nothing from the remote yet: only the remote's "
                    "START can give the go (Ctrl-C ends the wait; scripts pass --yes)",
                )
            self.remote.take_pressed()
            if self.keyboard is not None:
                self.keyboard.clear_go()
            while True:
                now = time.perf_counter()
                self._feed_safety(now)
                who = self._stop_request()
                if who is not None:
                    self.outcome = "aborted"
                    self.events("aborted", phase="ramp", by=who, sent="nothing")
                    return False
                by = "remote START" if "start" in self.remote.take_pressed() else None
                if self.keyboard is not None and self.keyboard.take_go():
                    by = "keyboard Enter"
                if by is not None:
                    age = now - self.low.latest()[1]
                    if age <= cfg.safety.watchdog_s:
                        self.events("go", phase="ramp", by=by)
                        break
                    self.events(
                        "go_ignored", by=by, reason=f"rt/lowstate is {1e3 * age:.0f} ms old"
                    )
                self._status(now, "waiting for the go")
                self._check_state_flows(now)
                time.sleep(0.01)
        now = time.perf_counter()
        self._feed_safety(now)
        self.safety.start_ramp(now)
        return True

    def _dry_run(self) -> None:
        """The state lines until ``duration_s`` or a stop; nothing is sent."""
        cfg = self.cfg
        t0 = time.perf_counter()
        end = None if cfg.duration_s is None else t0 + cfg.duration_s
        self.events(
            "dry_run",
            message=f"nothing is sent; the state every {cfg.status_every_s:g} s until "
            + ("a stop" if end is None else f"{cfg.duration_s:g} s have passed or a stop")
            + " (the remote's B, any key, Ctrl-C)",
        )
        while True:
            now = time.perf_counter()
            self._feed_safety(now)
            who = self._stop_request()
            if who is not None:
                self.events("dry_run_stop", by=who)
                break
            self._status(now, "dry run")
            if end is not None and now >= end:
                break
            self._check_state_flows(now)
            time.sleep(0.01)
        self.outcome = "dry_run"

    def _policy_go(self, now: float, stand_end: float) -> bool:
        """The second go (the remote's A or Enter, latched since the stand began; ``yes``
        skips it), and at least ``stand_s`` of standing."""
        if self._policy_go_by is None:
            if self.cfg.yes:
                self._policy_go_by = "--yes"
            else:
                if "A" in self.remote.take_pressed():
                    self._policy_go_by = "remote A"
                if self.keyboard is not None and self.keyboard.take_go():
                    self._policy_go_by = "keyboard Enter"
            if self._policy_go_by is None:
                self._status(now, "standing, waiting for the go")
        if now < stand_end or self._policy_go_by is None:
            return False
        self.events("go", phase="policy", by=self._policy_go_by)
        return True

    # ------------------------------------------------------------------ the loop

    def _sleep_until(self, t: float) -> None:
        """Sleep until ``t`` in slices of at most 5 ms, checking the watchdog and the
        operator's stops."""
        while True:
            now = time.perf_counter()
            if self.safety.state in ("ramp", "running"):
                if self.safety.check_watchdog(now):
                    self._send(self.safety.command(now))
                else:
                    self._check_stop(now)
            left = t - now
            if left <= 0:
                return
            time.sleep(min(left, 0.005))

    def _loop(self) -> None:
        """The control loop: every tick runs the pipeline state (:meth:`_state_step`),
        command (:meth:`_command_step`), then while the safety layer runs: velocity and
        policy (:meth:`_policy_step`), and safety (:meth:`_safety_step`), until damping or
        the end of the run."""
        t_next = time.perf_counter()
        while True:
            self._sleep_until(t_next)
            if self.safety.state == "damping":
                return
            tick = self._state_step()
            if tick is _STOP:
                return
            if tick is _AGAIN:
                continue
            if tick is _SKIP:
                t_next += self.period
                continue
            tick.command = self._command_step(tick.now)
            tick.v_est = self.estimator.velocity_b()
            if self.safety.state == "running" and not self._policy_step(tick):
                return
            self._safety_step(tick)
            if self._walk_over(tick.now):
                return
            t_next = self._next_tick(t_next)

    def _state_step(self) -> _Tick | str:
        """The first rt/lowstate that arrives after the tick's time, through the safety
        layer. Returns the tick, or :data:`_STOP` (damping: the watchdog, a tilt, the
        operator's stop; its first command sent), :data:`_AGAIN` (no new state within the
        watchdog's time, the watchdog not tripped: wait again) or :data:`_SKIP` (the safety
        layer refused the state: the next tick)."""
        safety = self.safety
        _, arrival, seq_now = self.low.latest()
        if not self.low.wait_newer(seq_now, arrival + self.cfg.safety.watchdog_s):
            if safety.check_watchdog(time.perf_counter()):
                self._send(safety.command(time.perf_counter()))
                return _STOP
            return _AGAIN
        msg, arrival, seq = self.low.latest()
        state = sdk.lowstate_to_state(msg, arrival)
        self._fed_seq, self._last_state = seq, state
        now = time.perf_counter()
        if not safety.observe(now, state):
            return _SKIP
        if safety.state == "damping":  # tilt
            self._send(safety.command(now))
            return _STOP
        if self._check_stop(now):
            return _STOP
        return _Tick(now, arrival, state)

    def _command_step(self, now: float) -> np.ndarray:
        """The velocity command (vx, vy, yaw rate): the remote's sticks with ``joystick``,
        else ``command``."""
        if self.joystick is not None:
            rs, age, _ = self.remote.sticks(now)
            command, _ = self.joystick(rs, age)
            return command
        return np.asarray(self.cfg.command, np.float64)

    def _policy_step(self, tick: _Tick) -> bool:
        """While the safety layer runs: the home pose until the policy's go, then the
        velocity step, the bandit's step and the policy's joint targets (into ``tick``).
        False when the velocity source stopped (damping, its first command sent)."""
        now = tick.now
        if self._stand_end is None:
            self._start_stand(now)
        if self.policy_started_at is None and not self._policy_go(now, self._stand_end):
            tick.target = SDK_HOME_POS
            return True
        v_b = self._velocity_step(tick)
        if v_b is None:  # damping: the source stopped
            self._send(self.safety.command(now))
            return False
        st = tick.state
        rs = RobotState(
            base_lin_vel_b=v_b,
            base_ang_vel_b=st.gyro,
            projected_gravity_b=projected_gravity(st.quat),
            joint_pos=st.q,
            joint_vel=st.dq,
        )
        if self.policy_started_at is None:
            self._start_policy(now)
        elif self.schedule is not None:
            self._bandit_step(tick, rs)
        self._act(tick, rs)
        return True

    def _velocity_step(self, tick: _Tick) -> np.ndarray | None:
        """The policy's base velocity under ``velocity_source`` (None: damping), the
        estimator's and the sport mode's into ``tick``."""
        v_b, tick.v_est, tick.v_sport = self._velocity(tick.now)
        return v_b

    def _start_stand(self, now: float) -> None:
        """The stand begins: at least ``stand_s``, and the second go latched from now."""
        self._stand_end = now + self.cfg.stand_s
        self.events(
            "waiting_for_go",
            phase="policy",
            prompt="standing: press A on the remote or Enter here to start the "
            "policy (B or any other key: damping)",
            at_least_s=self.cfg.stand_s,
        )
        self.remote.take_pressed()
        if self.keyboard is not None:
            self.keyboard.clear_go()

    def _start_policy(self, now: float) -> None:
        """The policy's first tick: the run's clock starts, and the bandit's first block."""
        cfg = self.cfg
        self.policy_started_at = now
        self._walk_end = None if cfg.duration_s is None else now + cfg.duration_s
        self.events(
            "policy_start",
            policy=self.policies[self.arm].name,
            velocity_source=self.source,
        )
        if self.schedule is not None:
            self.arm = self._select()

    def _act(self, tick: _Tick, rs: RobotState) -> None:
        """The arm's policy on the state: observation, joint targets and action into
        ``tick``; the action before it kept for the next step's reward."""
        ctrl = self.controllers[self.arm]
        self._prev_action = ctrl.last_action.copy()
        tick.obs_row = ctrl.observation(rs, tick.command)[0]
        tick.target = ctrl(rs, tick.command)
        tick.action = ctrl.last_action.copy()

    def _safety_step(self, tick: _Tick) -> None:
        """The safety layer's command for the tick's target (the ramp, the stand or the
        policy's), sent and recorded."""
        cmd = self.safety.command(tick.now, tick.target)
        if cmd is None:
            return
        t_out = self._send(cmd)
        self.latencies.append(t_out - tick.arrival)
        self._rows.append(
            {
                "t": tick.now,
                "arrival": tick.arrival,
                "sent": t_out,
                "state": cmd.state,
                "command": tick.command,
                "obs": tick.obs_row,
                "action": tick.action,
                "target": cmd.q,
                "arm": self.arm,
                "v_est": tick.v_est,
                "v_sport": tick.v_sport,
                "source": self.source if tick.obs_row is not None else "",
                "foot_force": tick.state.foot_force,
            }
        )

    def _walk_over(self, now: float) -> bool:
        """Damping (``end_of_run``) once the policy ran ``duration_s``; True if so."""
        if self._walk_end is None or now < self._walk_end:
            return False
        if self.schedule is not None and self.schedule.steps:
            self.events(
                "block_aborted", arm=self.arm, steps=self.schedule.steps, reason="end of run"
            )
        self.safety.damp(now, "end_of_run", duration_s=self.cfg.duration_s)
        return True

    def _next_tick(self, t_next: float) -> float:
        """The next tick's time; after an overrun of more than a period, now (logged)."""
        t_next += self.period
        if time.perf_counter() > t_next + self.period:
            self.events("overrun", behind_s=time.perf_counter() - t_next)
            t_next = time.perf_counter()
        return t_next

    # ------------------------------------------------------------------ bandit

    def _bandit_step(self, tick: _Tick, rs: RobotState) -> None:
        """The step's :class:`HardwareReward` into the block
        (:class:`riskloco.bandit.selector.BlockSchedule`); at the block's end the bandit is
        updated and picks the next arm, which starts from the last action."""
        ctrl = self.controllers[self.arm]
        reward = self.reward(
            cmd=tick.command,
            v_b=rs.base_lin_vel_b,
            gyro=tick.state.gyro,
            grav=rs.projected_gravity_b,
            action=ctrl.last_action.astype(np.float64),
            last_action=self._prev_action.astype(np.float64),
            tau_est=tick.state.tau_est,
        )
        if self.schedule.add(reward):
            self._end_block()
            self.arm = self._select()
            self.controllers[self.arm].last_action = ctrl.last_action.copy()

    def _select(self) -> int:
        """A new block: the bandit's arm for it (logged)."""
        arm = int(self.schedule.start())
        self.events("block_start", arm=arm, policy=self.policies[arm].name, block=len(self.blocks))
        return arm

    def _end_block(self) -> None:
        """The block that just ended (the bandit already has its return), recorded."""
        rec = {
            "block": len(self.blocks),
            "arm": self.arm,
            "policy": self.policies[self.arm].name,
            "return": float(self.schedule.ret),
            "steps": self.schedule.steps,
            "counts": np.asarray(self.bandit.counts).tolist(),
        }
        self.blocks.append(rec)
        self.events("block", **rec)

    # ------------------------------------------------------------------ results

    def summary(self) -> dict[str, Any]:
        lat = np.asarray(self.latencies) * 1e3
        per = np.diff(np.asarray([r["sent"] for r in self._rows])) * 1e3 if self._rows else []
        per = np.asarray(per)
        out: dict[str, Any] = {
            "outcome": self.outcome or self.safety.damping_reason,
            "ticks": len(self._rows),
            "motion_switcher": self.mode,
            "damping_held_s": self.hold_s,
            "signal": self._signal[0] if self._signal else None,
            "signals_ignored": [n for n, _ in self._late_signals],
            "lowstate": self.low.rate_stats() if self.low is not None else None,
            "remote": self.remote.describe(),
            "keyboard": self.keyboard.mode if self.keyboard is not None else "off",
            "safety": self.safety.summary(),
            "velocity_source": self.source,
            "velocity_source_switches": self.source_switches,
            "estimator_updates": self.estimator.updates,
            "estimator_us": {  # per batch of rt/lowstate samples, decoding included
                "mean": 1e6 * self._est_time / max(self._est_calls, 1),
                "max": 1e6 * self._est_max,
            },
            "walk_s": (
                (self._rows[-1]["t"] - self.policy_started_at)
                if self.policy_started_at is not None and self._rows
                else 0.0
            ),
        }
        if lat.size:
            out["latency_ms"] = {
                "mean": float(lat.mean()),
                "p50": float(np.percentile(lat, 50)),
                "p99": float(np.percentile(lat, 99)),
                "max": float(lat.max()),
            }
        if per.size:
            out["period_ms"] = {
                "mean": float(per.mean()),
                "std": float(per.std()),
                "max_abs_dev": float(np.max(np.abs(per - self.period * 1e3))),
            }
        if self.blocks:
            out["blocks"] = self.blocks
        return out

    def _write_record(self) -> None:
        if self.cfg.record is None:
            return
        from riskloco.io import atomic_path

        rows = self._rows
        nan_act = np.full(self.num_actions, np.nan)

        def col(k: str, fill: Any) -> np.ndarray:
            return np.array([fill if r[k] is None else r[k] for r in rows]) if rows else np.zeros(0)

        with atomic_path(Path(self.cfg.record)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    t=col("t", np.nan),
                    arrival=col("arrival", np.nan),
                    sent=col("sent", np.nan),
                    state=np.array([r["state"] for r in rows]),
                    command=col("command", np.zeros(3)),
                    obs=col("obs", np.full(self.num_obs, np.nan)),
                    action=col("action", nan_act),
                    target=col("target", np.full(12, np.nan)),  # 12 motors
                    arm=col("arm", -1),
                    v_est=col("v_est", np.full(3, np.nan)),
                    v_sport=col("v_sport", np.full(3, np.nan)),
                    source=np.array([r["source"] for r in rows]),
                    foot_force=col("foot_force", np.full(4, np.nan)),
                    wall_minus_mono=time.time() - time.perf_counter(),
                )

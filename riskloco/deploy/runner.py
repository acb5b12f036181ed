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

Where each part lives: :class:`Deployer` (here) runs the phases in turn under the stop
signals and holds the damping; :mod:`riskloco.deploy.link` is the robot's DDS side (readers,
the estimator's hook, the writer, the operator's stops); :mod:`riskloco.deploy.preflight`
the checks before anything moves; :mod:`riskloco.deploy.go` the operator's goes;
:mod:`riskloco.deploy.control` the control loop, each tick a pipeline of steps, one method
each: state (the new ``rt/lowstate`` through the safety layer), command, velocity and policy
(while the safety layer runs), safety (the command sent and recorded);
:mod:`riskloco.deploy.bandit_block` the bandit's blocks, the loop's plug-in;
:mod:`riskloco.deploy.recorder` the per-tick record; :mod:`riskloco.deploy.signals` the
robot's signals and :class:`HardwareReward`.
"""

from __future__ import annotations

import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

from riskloco.deploy import sdk
from riskloco.deploy.bandit_block import BanditBlocks
from riskloco.deploy.control import ControlLoop
from riskloco.deploy.estimator import EstimatorConfig
from riskloco.deploy.go import dry_run, wait_go
from riskloco.deploy.link import RobotLink
from riskloco.deploy.operator import JoystickCommand, Keyboard
from riskloco.deploy.preflight import DeployRefused, Preflight
from riskloco.deploy.recorder import Recorder
from riskloco.deploy.robot import OnnxPolicy
from riskloco.deploy.safety import EventLog, SafetyConfig, SafetyLayer
from riskloco.deploy.signals import (
    SPORT_VELOCITY_FRAMES,
    HardwareReward,
    RobotFrame,
    RobotSignals,
    projected_gravity,
    sport_velocity_body,
)
from riskloco.domains import Checked, DomainError, Each, Int, Maybe, OneOf, Real, Text
from riskloco.paths import OutputFile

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
    "COMMAND_LIMITS",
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


# ------------------------------------------------------------------------------ config


#: |command| per axis (vx m/s, vy m/s, yaw rate rad/s): the largest command ``command`` and
#: the remote's full stick deflection (``joystick_max``) may ask for
COMMAND_LIMITS = (1.5, 1.0, 2.0)

_ABOVE_0 = Real(0.0, lo_open=True)
_AT_LEAST_0 = Real(0.0)


@dataclass(frozen=True)
class DeployConfig(Checked):
    """How ``riskloco deploy`` runs (the policy's gains come from the policy file). A checked
    config: every field declares its domain, the rules between fields are
    :meth:`cross_checks`."""

    interface: Annotated[str, Text()] = "lo"
    """Network interface wired to the robot (e.g. eth0 / enp3s0 on 192.168.123.x; lo for the
    sim bridge)."""
    domain_id: Annotated[int, Int(0, sdk.MAX_DOMAIN_ID)] = 0
    """DDS domain id (the Go2 uses 0)."""
    rate_hz: Annotated[float, Real(10.0, 500.0)] = 50.0
    """Control rate (the training's: 50 Hz)."""
    duration_s: Annotated[float | None, Maybe(_ABOVE_0)] = None
    """Run the policy this long after the ramp and the stand, then damp (None: until a stop).
    With ``dry_run``: how long to print the state (None: until a stop)."""
    command: Annotated[tuple[float, float, float], Each(Real(), n=3)] = (0.0, 0.0, 0.0)
    """Velocity command (vx m/s, vy m/s, yaw rate rad/s) when the joystick is not used
    (|each| within :data:`COMMAND_LIMITS`)."""
    joystick: bool = False
    """Take the command from the remote's sticks instead of ``command`` (its keys are read
    either way: START and A are the go, B is damping)."""
    joystick_max: Annotated[tuple[float, float, float], Each(_AT_LEAST_0, n=3)] = (1.0, 0.5, 1.0)
    """Command at full stick deflection (vx, vy, yaw rate; each within
    :data:`COMMAND_LIMITS`)."""
    sport_velocity_frame: Annotated[str, OneOf(SPORT_VELOCITY_FRAMES)] = "world"
    """Frame of rt/sportmodestate's velocity: world (rotated into the base frame) or body."""
    velocity_source: Annotated[str, OneOf(VELOCITY_SOURCES)] = "estimator"
    """Base linear velocity from: estimator (IMU + leg kinematics from rt/lowstate,
    riskloco.deploy.estimator), sport (rt/sportmodestate, which a released Go2 does not
    publish; damping when it stops) or auto (sport while it arrives, else the estimator)."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    """The base-velocity estimator's parameters."""
    stand_s: Annotated[float, _AT_LEAST_0] = 1.0
    """Hold the home pose at least this long after the ramp before the policy starts (s)."""
    connect_timeout_s: Annotated[float, _ABOVE_0] = 10.0
    """Give up (sending nothing) when no rt/lowstate arrived within this time (s)."""
    damping_hold_s: Annotated[float, _AT_LEAST_0] = 1.0
    """After damping starts, keep sending the damping command this long, then exit (s)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """The safety layer's limits."""
    log: Annotated[str | None, Maybe(OutputFile())] = None
    """Append the event log (JSON lines) to this file."""
    record: Annotated[str | None, Maybe(OutputFile(suffixes=(".npz",)))] = None
    """Write a per-tick record (.npz: times, latency, observation, action, command) here."""
    rt_priority: Annotated[int, Int(0, 99)] = 0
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
    mode_timeout_s: Annotated[float, _ABOVE_0] = 3.0
    """Wait this long for the motion switcher's answer (s)."""
    release_timeout_s: Annotated[float, _ABOVE_0] = 15.0
    """Give up releasing the sport mode after this long (s)."""
    source_timeout_s: Annotated[float, _ABOVE_0] = 1.0
    """The velocity source must deliver within this time after the first state (s)."""
    dry_run: bool = False
    """Every check, then the state lines until ``duration_s`` or a stop: nothing is sent."""
    status_every_s: Annotated[float, _ABOVE_0] = 2.0
    """A ``state`` line this often while waiting for a go and in a dry run (s)."""

    def cross_checks(self, flag: Any) -> None:
        """The rules between fields (``flag(name)`` names a field): the command and the
        stick's full deflection within :data:`COMMAND_LIMITS` per axis; releasing the sport
        mode only with the mode check that finds it."""
        vx, vy, yaw = COMMAND_LIMITS
        allowed = f"(vx, vy, yaw rate) with |vx| <= {vx:g}, |vy| <= {vy:g}, |yaw rate| <= {yaw:g}"
        for name in ("command", "joystick_max"):
            value = tuple(getattr(self, name))
            if any(abs(c) > m for c, m in zip(value, COMMAND_LIMITS)):
                raise DomainError(flag(name), value, allowed)
        if self.release_sport_mode and not self.mode_check:
            raise ValueError(
                f"{flag('release_sport_mode')} needs {flag('mode_check')} True (the motion "
                f"switcher's check finds the controller to release), got {flag('mode_check')} "
                "False: drop --skip-mode-check, or drop --release-sport-mode"
            )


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
    given); an alpha-conditioned one of either at its level, ``FILE@ALPHA``. Raises
    ValueError for a missing file, another suffix, a level where none belongs or none where
    one must be, or a policy that does not fit the Go2 env
    (:func:`riskloco.rl.checkpoint.check_policy_fits` with :func:`go2_policy_sizes`)."""
    from riskloco.rl.checkpoint import split_alpha_spec

    text, alpha = split_alpha_spec(path)
    p = Path(text)
    if not p.is_file():
        raise ValueError(f"policy file not found: {p}")
    suffix = p.suffix.lower()
    if suffix == ".onnx":
        pol, d, name = _load_onnx(p, alpha)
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


def _load_onnx(p: Path, alpha: float | None = None) -> tuple[Any, dict[str, float], str]:
    """An exported policy (an alpha-conditioned one at ``alpha``), its sizes read from the
    ONNX graph's input and output shapes."""
    from riskloco.rl.checkpoint import check_policy_fits

    pol = OnnxPolicy(p, alpha)
    shape = pol.session.get_inputs()[0].shape
    out = pol.session.get_outputs()[0].shape
    spec = {"num_obs": shape[-1], "num_actions": out[-1]}
    check_policy_fits(spec, p, *go2_policy_sizes(), command="deploy", kind="ONNX policy")
    d = {"kp": 25.0, "kd": 0.5, "action_scale": 0.25, "clip_actions": 100.0}
    return pol, d, p.stem + (f"@{alpha:g}" if alpha is not None else "")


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


# ------------------------------------------------------------------------------ the run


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


class Deployer:
    """Runs :class:`DeployConfig` with one policy, or a family under a bandit: the phases in
    turn (:meth:`run`), composed of the robot's link (:attr:`link`), the pre-flight checks
    (:attr:`preflight`), the control loop (:attr:`control`) with the bandit's blocks as its
    plug-in (:attr:`bandit_blocks`, None for one policy), and the record
    (:attr:`recorder`)."""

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
        bandit = None
        if select is not None:
            from riskloco import bandit as bandit_mod
            from riskloco.bandit.selector import check_block_steps

            check_block_steps(block_steps)
            bandit = bandit_mod.make(select, len(policies))
        self.cfg = cfg
        self.policies = policies
        self.events = events or EventLog(cfg.log)
        self.safety = SafetyLayer(p0.kp, p0.kd, cfg.safety, self.events)
        self.period = 1.0 / cfg.rate_hz
        _, self.num_obs, self.num_actions = go2_policy_sizes()
        self.reward = HardwareReward(self.period)
        self.link = RobotLink(cfg, self.safety, self.events)
        self.preflight = Preflight(cfg, self.link, self.events)
        self.recorder = Recorder(self.num_obs, self.num_actions, self.period)
        self.bandit_blocks = None
        if bandit is not None:
            names = [p.name for p in policies]
            self.bandit_blocks = BanditBlocks(bandit, names, block_steps, self.reward, self.events)
        self.control = ControlLoop(
            cfg, self.link, self.events, policies, self.recorder, self.bandit_blocks
        )
        self.outcome: str | None = None
        self.hold_s = 0.0
        self._signal: tuple[str, float] | None = None
        self._late_signals: list[tuple[str, float]] = []
        self._holding = False

    @property
    def blocks(self) -> list[dict[str, Any]]:
        """The bandit's ended blocks (empty for one policy)."""
        return self.bandit_blocks.blocks if self.bandit_blocks is not None else []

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

    def _phases(self) -> None:
        """Connect, the pre-flight checks, then a dry run, or the operator's go and the
        control loop."""
        cfg, link = self.cfg, self.link
        link.keyboard = Keyboard(cfg.keyboard)
        link.connect()
        self.preflight.run()
        if cfg.dry_run:
            dry_run(cfg, link, self.events)
            self.outcome = "dry_run"
        elif wait_go(cfg, link, self.events):
            self.control.run()
        else:
            self.outcome = "aborted"

    def _run_guarded(self) -> BaseException | None:
        """The run's phases under the stop signals; any way out damps (if anything was sent)
        and holds the damping. Returns the error that ended the run (None: none)."""
        old: dict[int, Any] = {}
        error: BaseException | None = None
        try:
            old = self._install_signals()
            self._phases()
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
            if self.link.keyboard is not None:
                self.link.keyboard.close()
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
        if self.cfg.record is not None:
            self.recorder.write(self.cfg.record)
        self.events.close()
        self.link.close()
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
        if self.link.part is None or not self.safety.sent_anything:
            return
        self.safety.damp(time.perf_counter(), "stop")
        t0 = time.perf_counter()
        end = t0 + self.cfg.damping_hold_s
        n = 0
        while True:
            self.link.send(self.safety.command(time.perf_counter()))
            n += 1
            if time.perf_counter() >= end:
                break
            time.sleep(self.period)
        self.hold_s = time.perf_counter() - t0
        self.events("damping_held", seconds=self.hold_s, commands=n)

    # ------------------------------------------------------------------ results

    def summary(self) -> dict[str, Any]:
        """The run in figures (the ``stop`` event's fields, and ``blocks`` under a bandit)."""
        link, control, rec = self.link, self.control, self.recorder
        out: dict[str, Any] = {
            "outcome": self.outcome or self.safety.damping_reason,
            "ticks": rec.ticks,
            "motion_switcher": self.preflight.mode,
            "damping_held_s": self.hold_s,
            "signal": self._signal[0] if self._signal else None,
            "signals_ignored": [n for n, _ in self._late_signals],
            "lowstate": link.low.rate_stats() if link.low is not None else None,
            "remote": link.remote.describe(),
            "keyboard": link.keyboard.mode if link.keyboard is not None else "off",
            "safety": self.safety.summary(),
            "velocity_source": control.velocity.source,
            "velocity_source_switches": control.velocity.switches,
            "estimator_updates": link.estimator.updates,
            "estimator_us": link.estimator_us(),  # per batch of rt/lowstate samples
            "walk_s": rec.walk_s(control.policy_started_at),
        }
        out.update(rec.timing())
        if self.blocks:
            out["blocks"] = self.blocks
        return out

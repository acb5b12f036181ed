"""The control loop at ``rate_hz``, after the operator's first go: the ramp, the stand (until
the second go, :class:`riskloco.deploy.go.PolicyGo`), then the policy, until damping or the
end of the run. Each tick is a pipeline of steps, one method each: state (the first new
``rt/lowstate`` through the safety layer), command, velocity and policy (while the safety
layer runs; the bandit's blocks, :mod:`riskloco.deploy.bandit_block`, plug in here), and
safety (the command sent and recorded, :class:`riskloco.deploy.recorder.Recorder`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from riskloco.deploy import sdk
from riskloco.deploy.go import PolicyGo
from riskloco.deploy.operator import JoystickCommand
from riskloco.deploy.robot import PolicyController, RobotState
from riskloco.deploy.safety import SDK_HOME_POS
from riskloco.deploy.signals import projected_gravity, sport_velocity_body

if TYPE_CHECKING:
    from riskloco.deploy.bandit_block import BanditBlocks
    from riskloco.deploy.link import RobotLink
    from riskloco.deploy.recorder import Recorder
    from riskloco.deploy.runner import DeployConfig, LoadedPolicy
    from riskloco.deploy.safety import EventLog

__all__ = ["Tick", "VelocitySource", "ControlLoop"]


@dataclass
class Tick:
    """One control tick, filled in by the loop's steps in turn: the state's time and arrival
    and the state (:meth:`ControlLoop.state_step`), the command, the velocities, the policy's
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


class VelocitySource:
    """The observation's base linear velocity under ``velocity_source`` (see
    :mod:`riskloco.deploy.runner`): :attr:`source` is the one in use, :attr:`switches` how
    often it changed; each change is logged with its reason."""

    def __init__(self, cfg: DeployConfig, link: RobotLink, events: EventLog):
        self.cfg = cfg
        self.link = link
        self.events = events
        self.source: str | None = None  # the velocity source in use while the policy runs
        self.switches = 0

    def __call__(self, now: float) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """``(v_b for the policy or None after damping, estimator's v_b, sport-mode v_b or
        NaN)`` under ``velocity_source``; logs a change of source."""
        cfg, link = self.cfg, self.link
        sm, st, _ = link.sport.latest()
        fresh = sm is not None and now - st <= cfg.safety.watchdog_s
        v_sport = sport_velocity_body(sm, cfg.sport_velocity_frame) if fresh else np.full(3, np.nan)
        v_est = link.estimator.velocity_b()
        src = cfg.velocity_source
        if src == "auto":
            src = "sport" if fresh else "estimator"
        if src == "sport" and not fresh:
            link.safety.damp(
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
            bad = link.low.hook_error
            if bad is None and not np.all(np.isfinite(v_est)):
                bad = f"non-finite estimate {v_est.tolist()}"
            if bad is not None:
                link.safety.damp(now, "estimator", error=bad)
                return None, v_est, v_sport
        if src != self.source:
            self._switch(src, now, sm, st, fresh)
        return (v_sport if src == "sport" else v_est), v_est, v_sport

    def _switch(self, src: str, now: float, sm: Any, st: float, fresh: bool) -> None:
        """The source becomes ``src`` (logged, with why: the sport-mode state's age under
        ``auto``)."""
        if self.cfg.velocity_source == "auto":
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
            self.switches += 1
        self.events(
            "velocity_source", source=src, previous=self.source, reason=reason,
            estimator_updates=self.link.estimator.updates,
        )  # fmt: skip
        self.source = src


class ControlLoop:
    """The tick pipeline for ``policies`` (one, or a family whose arm ``blocks`` picks) on
    ``link``, every command recorded in ``recorder``. :attr:`arm` is the policy that acts,
    :attr:`policy_started_at` the policy's first tick (None before)."""

    def __init__(
        self,
        cfg: DeployConfig,
        link: RobotLink,
        events: EventLog,
        policies: list[LoadedPolicy],
        recorder: Recorder,
        blocks: BanditBlocks | None = None,
    ):
        self.cfg = cfg
        self.link = link
        self.safety = link.safety
        self.events = events
        self.policies = policies
        self.controllers = [
            PolicyController(p.policy, p.action_scale, p.clip_actions) for p in policies
        ]
        self.recorder = recorder
        self.blocks = blocks
        self.period = 1.0 / cfg.rate_hz
        self.joystick = JoystickCommand(cfg.joystick_max) if cfg.joystick else None
        self.velocity = VelocitySource(cfg, link, events)
        self.go = PolicyGo(cfg, link, events)
        self.arm = 0
        self.policy_started_at: float | None = None
        self.walk_end: float | None = None  # when the policy's run ends (duration_s)
        self.prev_action = np.zeros(recorder.num_actions, np.float32)  # the action before

    def run(self) -> None:
        """The control loop: every tick runs the pipeline state (:meth:`state_step`),
        command (:meth:`command_step`), then while the safety layer runs: velocity and
        policy (:meth:`policy_step`), and safety (:meth:`safety_step`), until damping or
        the end of the run."""
        t_next = time.perf_counter()
        while True:
            self._sleep_until(t_next)
            if self.safety.state == "damping":
                return
            tick = self.state_step()
            if tick is _STOP:
                return
            if tick is _AGAIN:
                continue
            if tick is _SKIP:
                t_next += self.period
                continue
            tick.command = self.command_step(tick.now)
            tick.v_est = self.link.estimator.velocity_b()
            if self.safety.state == "running" and not self.policy_step(tick):
                return
            self.safety_step(tick)
            if self._walk_over(tick.now):
                return
            t_next = self._next_tick(t_next)

    def _sleep_until(self, t: float) -> None:
        """Sleep until ``t`` in slices of at most 5 ms, checking the watchdog and the
        operator's stops."""
        while True:
            now = time.perf_counter()
            if self.safety.state in ("ramp", "running"):
                if self.safety.check_watchdog(now):
                    self.link.send(self.safety.command(now))
                else:
                    self.link.check_stop(now)
            left = t - now
            if left <= 0:
                return
            time.sleep(min(left, 0.005))

    def state_step(self) -> Tick | str:
        """The first rt/lowstate that arrives after the tick's time, through the safety
        layer. Returns the tick, or :data:`_STOP` (damping: the watchdog, a tilt, the
        operator's stop; its first command sent), :data:`_AGAIN` (no new state within the
        watchdog's time, the watchdog not tripped: wait again) or :data:`_SKIP` (the safety
        layer refused the state: the next tick)."""
        safety, link = self.safety, self.link
        _, arrival, seq_now = link.low.latest()
        if not link.low.wait_newer(seq_now, arrival + self.cfg.safety.watchdog_s):
            if safety.check_watchdog(time.perf_counter()):
                link.send(safety.command(time.perf_counter()))
                return _STOP
            return _AGAIN
        msg, arrival, seq = link.low.latest()
        state = sdk.lowstate_to_state(msg, arrival)
        link.fed_seq, link.last_state = seq, state
        now = time.perf_counter()
        if not safety.observe(now, state):
            return _SKIP
        if safety.state == "damping":  # tilt
            link.send(safety.command(now))
            return _STOP
        if link.check_stop(now):
            return _STOP
        return Tick(now, arrival, state)

    def command_step(self, now: float) -> np.ndarray:
        """The velocity command (vx, vy, yaw rate): the remote's sticks with ``joystick``,
        else ``command``."""
        if self.joystick is not None:
            rs, age, _ = self.link.remote.sticks(now)
            command, _ = self.joystick(rs, age)
            return command
        return np.asarray(self.cfg.command, np.float64)

    def policy_step(self, tick: Tick) -> bool:
        """While the safety layer runs: the home pose until the policy's go, then the
        velocity step, the bandit's step and the policy's joint targets (into ``tick``).
        False when the velocity source stopped (damping, its first command sent)."""
        now = tick.now
        if self.go.stand_end is None:
            self.go.start_stand(now)
        if self.policy_started_at is None and not self.go.ready(now):
            tick.target = SDK_HOME_POS
            return True
        v_b, tick.v_est, tick.v_sport = self.velocity(now)
        if v_b is None:  # damping: the source stopped
            self.link.send(self.safety.command(now))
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
        elif self.blocks is not None:
            self._block_step(tick, rs)
        self._act(tick, rs)
        return True

    def _start_policy(self, now: float) -> None:
        """The policy's first tick: the run's clock starts, and the bandit's first block."""
        cfg = self.cfg
        self.policy_started_at = now
        self.walk_end = None if cfg.duration_s is None else now + cfg.duration_s
        self.events(
            "policy_start",
            policy=self.policies[self.arm].name,
            velocity_source=self.velocity.source,
        )
        if self.blocks is not None:
            self.arm = self.blocks.start()

    def _block_step(self, tick: Tick, rs: RobotState) -> None:
        """The step into the bandit's block; at a block's end the next arm starts from the
        last action."""
        ctrl = self.controllers[self.arm]
        arm = self.blocks.step(self.arm, tick, rs, ctrl.last_action, self.prev_action)
        if arm is not None:
            self.arm = arm
            self.controllers[arm].last_action = ctrl.last_action.copy()

    def _act(self, tick: Tick, rs: RobotState) -> None:
        """The arm's policy on the state: observation, joint targets and action into
        ``tick``; the action before it kept for the next step's reward."""
        ctrl = self.controllers[self.arm]
        self.prev_action = ctrl.last_action.copy()
        tick.obs_row = ctrl.observation(rs, tick.command)[0]
        tick.target = ctrl(rs, tick.command)
        tick.action = ctrl.last_action.copy()

    def safety_step(self, tick: Tick) -> None:
        """The safety layer's command for the tick's target (the ramp, the stand or the
        policy's), sent and recorded."""
        cmd = self.safety.command(tick.now, tick.target)
        if cmd is None:
            return
        sent = self.link.send(cmd)
        self.recorder.add(tick, cmd, sent, self.arm, self.velocity.source)

    def _walk_over(self, now: float) -> bool:
        """Damping (``end_of_run``) once the policy ran ``duration_s``; True if so."""
        if self.walk_end is None or now < self.walk_end:
            return False
        if self.blocks is not None:
            self.blocks.end_of_run(self.arm)
        self.safety.damp(now, "end_of_run", duration_s=self.cfg.duration_s)
        return True

    def _next_tick(self, t_next: float) -> float:
        """The next tick's time; after an overrun of more than a period, now (logged)."""
        t_next += self.period
        if time.perf_counter() > t_next + self.period:
            self.events("overrun", behind_s=time.perf_counter() - t_next)
            t_next = time.perf_counter()
        return t_next

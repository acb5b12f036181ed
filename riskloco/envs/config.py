"""Typed configuration of the Go2 velocity-tracking MDP.

One dataclass per component; every default is the paper's value where the paper gives one
(see ``../shared/PAPER-NOTES.md`` for the values it leaves open). Configs are frozen: derive a
variant with :func:`dataclasses.replace`, never by mutation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cache
from typing import Annotated, Any, ClassVar

import tyro

from riskloco.domains import SEED, Checked, Domain, Int, Maybe, Pair, Real, check_tree
from riskloco.envs.mdp.terms import reward, reward_fields
from riskloco.envs.tasks import GO2_ENV_ID, get_task
from riskloco.robots import get_robot
from riskloco.robots.go2 import INIT_BASE_HEIGHT
from riskloco.sim import SceneConfig, SimConfig

#: an observation-noise half-width, a randomisation half-width: >= 0
_WIDTH = Real(0.0, 1e3)
#: a reward weight: any finite number (a negative weight is a penalty)
_WEIGHT = Real(-1e6, 1e6)
#: a time in seconds
_SECONDS = Real(0.0, math.inf, lo_open=True)


@dataclass(frozen=True)
class ObservationNoiseConfig(Checked):
    """Uniform observation noise half-widths (the paper's randomisation table).

    The actor sees ``x + U(-w, w)``; the critic sees the noise-free observation.
    """

    base_lin_vel: Annotated[float, _WIDTH] = 0.1
    """half-width on the base linear velocity (m/s)."""
    base_ang_vel: Annotated[float, _WIDTH] = 0.2
    """half-width on the base angular velocity (rad/s)."""
    projected_gravity: Annotated[float, _WIDTH] = 0.05
    """half-width on the projected gravity (unit vector)."""
    joint_pos: Annotated[float, _WIDTH] = 0.01
    """half-width on the joint positions (rad)."""
    joint_vel: Annotated[float, _WIDTH] = 1.5
    """half-width on the joint velocities (rad/s)."""
    enabled: bool = True
    """add the noise (False: the actor sees the noise-free observation)."""


@dataclass(frozen=True)
class RewardsConfig(Checked):
    """The reward terms (the paper's reward table), each declared once: a field declared with
    :func:`~riskloco.envs.mdp.terms.reward` is a term, its name that of its function in
    :mod:`riskloco.envs.mdp.rewards`, its value the weight, its parameters other fields.

    Each step pays ``sum_k weight_k * term_k * control_dt``. A weight of 0 disables a term.
    """

    track_lin_vel_xy: Annotated[float, _WEIGHT] = reward(1.5, sigma="tracking_sigma")
    """exp(-||v*_xy - v_xy||^2 / sigma), base frame."""
    track_ang_vel_z: Annotated[float, _WEIGHT] = reward(0.75, sigma="tracking_sigma")
    """exp(-(w*_z - w_z)^2 / sigma), base frame."""
    lin_vel_z_l2: Annotated[float, _WEIGHT] = reward(-1.0)
    """v_z^2, base frame."""
    ang_vel_xy_l2: Annotated[float, _WEIGHT] = reward(-0.05)
    """||w_xy||^2, base frame."""
    joint_acc_l2: Annotated[float, _WEIGHT] = reward(-2.5e-7)
    """||qdd||^2 (finite difference over the control step)."""
    joint_torques_l2: Annotated[float, _WEIGHT] = reward(-2e-4)
    """||tau||^2, mean over the physics steps of the control step."""
    action_rate_l2: Annotated[float, _WEIGHT] = reward(-0.05)
    """||a_t - a_{t-1}||^2."""
    feet_air_time: Annotated[float, _WEIGHT] = reward(
        0.35, threshold="feet_air_time_threshold", min_command="feet_air_time_min_command"
    )
    """sum_f (t_air,f - threshold) at each touchdown, while ||v*_xy|| > min_command."""
    flat_orientation_l2: Annotated[float, _WEIGHT] = reward(-2.0)
    """||g_xy||^2, the tilt of the base."""
    tracking_sigma: Annotated[float, Real(0.0, 100.0, lo_open=True)] = 0.25
    """Tracking kernel width (the paper leaves it open; PAPER-NOTES)."""
    feet_air_time_threshold: Annotated[float, Real(0.0, 10.0)] = 0.5
    """Air time (s) above which a step earns the feet_air_time reward."""
    feet_air_time_min_command: Annotated[float, Real(0.0, 10.0)] = 0.1
    """Command speed (m/s) below which feet_air_time pays nothing (standing)."""
    clip_negative_total: bool = True
    """Clamp each step's total reward at >= 0 (as legged_gym does): measured to cut early
    falls about 3x in this project's probe (GO2-FACTS.md). Falls still cost return through
    early termination (fewer positive steps)."""

    def weights(self) -> dict[str, float]:
        """Term name -> weight, in declaration order."""
        return {f.name: getattr(self, f.name) for f in reward_fields(RewardsConfig)}


REWARD_TERM_NAMES: tuple[str, ...] = tuple(f.name for f in reward_fields(RewardsConfig))
"""The reward terms' names, derived from :class:`RewardsConfig` (not a second list)."""


@dataclass(frozen=True)
class CommandsConfig(Checked):
    """Velocity commands (vx, vy, yaw rate), resampled every ``resample_s`` seconds.

    With the curriculum on, commands are drawn from ``[-level, level]`` scaled per axis by the
    full ranges; the level starts at ``curriculum_start`` and grows by ``curriculum_step``
    whenever the mean linear-tracking reward of the episodes that ended in the last
    ``curriculum_window_s`` exceeds ``curriculum_threshold`` of its maximum (the reward of a
    full episode of perfect tracking), up to 1 (the full range).
    """

    lin_vel_x: Annotated[tuple[float, float], Pair(Real(-10.0, 10.0))] = (-1.0, 1.0)
    """full range of the forward velocity command (m/s)."""
    lin_vel_y: Annotated[tuple[float, float], Pair(Real(-10.0, 10.0))] = (-1.0, 1.0)
    """full range of the lateral velocity command (m/s)."""
    ang_vel_z: Annotated[tuple[float, float], Pair(Real(-10.0, 10.0))] = (-1.0, 1.0)
    """full range of the yaw-rate command (rad/s)."""
    resample_s: Annotated[float, _SECONDS] = 10.0
    """seconds between two command draws."""
    standing_fraction: Annotated[float, Real(0.0, 1.0)] = 0.02
    """share of draws that command standing still (all zero)."""
    curriculum: bool = True
    """grow the command range with the tracking reward (see the class docstring)."""
    curriculum_start: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.3
    """starting level of the curriculum, in (0, 1]."""
    curriculum_step: Annotated[float, Real(0.0, 1.0)] = 0.1
    """level increase per promotion."""
    curriculum_threshold: Annotated[float, Real(0.0, 1.0)] = 0.8
    """share of the maximal tracking reward that promotes the level."""
    curriculum_window_s: Annotated[float, _SECONDS] = 2.0
    """episodes that ended in this many seconds decide a promotion."""


@dataclass(frozen=True)
class RandomizationConfig(Checked):
    """Domain randomisation applied at reset (the paper's randomisation table)."""

    kp_range: Annotated[tuple[float, float], Pair(Real(0.0, 500.0))] = (22.0, 27.0)
    """PD stiffness drawn per world and joint at reset (N m/rad)."""
    kd_range: Annotated[tuple[float, float], Pair(Real(0.0, 50.0))] = (0.3, 0.7)
    """PD damping drawn per world and joint at reset (N m s/rad)."""
    # Random initial state at reset.
    yaw_range: Annotated[tuple[float, float], Pair(Real(-2 * math.pi, 2 * math.pi))] = (
        -math.pi,
        math.pi,
    )
    """initial heading drawn at reset (rad)."""
    xy_range: Annotated[float, Real(0.0, 100.0)] = 0.5
    """initial xy offset drawn in [-xy_range, xy_range] per axis (m)."""
    joint_pos_noise: Annotated[float, Real(0.0, 3.0)] = 0.2
    """initial joint-position offset half-width around the home pose (rad)."""
    base_lin_vel_range: Annotated[float, Real(0.0, 10.0)] = 0.3
    """initial base linear-velocity half-width (m/s)."""
    base_ang_vel_range: Annotated[float, Real(0.0, 10.0)] = 0.3
    """initial base angular-velocity half-width (rad/s)."""


@dataclass(frozen=True)
class TerminationConfig(Checked):
    """Terminations (failures). Time-outs are reported separately as truncations."""

    base_contact: bool = True
    """end the episode when the trunk touches the ground."""
    max_tilt_rad: Annotated[float, Real(0.0, math.pi, lo_open=True)] = 1.0
    """end the episode when the base tilts beyond this angle (rad)."""
    min_base_height: Annotated[float, Real(0.0, INIT_BASE_HEIGHT / 2)] = 0.12
    """end the episode when the base drops below this height (m; at most half the spawn
    height, or the robot would fall at its first step)."""


@dataclass(frozen=True)
class PerturbationConfig(Checked):
    """Out-of-distribution perturbations (the paper's environment table). All off by default.

    Named combinations live in :mod:`riskloco.envs.scenarios`.
    """

    # brownian: a random-walk bias on the linear-velocity observation; per control step the
    # bias moves by ``drift + brownian_sigma * N(0, 1)`` on each axis. It belongs to the
    # robot's velocity estimate, not to the episode: it persists across episode resets and
    # restarts from 0 every ``brownian_period_s`` of each world's own clock (a random phase
    # per world, so every episode, whatever its length or start, meets the same distribution
    # of biases: at drift 1e-3 and 50 Hz it ramps to 0.5 m/s per axis over a 10 s period).
    brownian_drift: Annotated[float, Real(-1.0, 1.0)] = 0.0
    """Brownian bias: drift per control step on each velocity axis (m/s)."""
    brownian_sigma: Annotated[float, Real(0.0, 1.0)] = 0.0
    """Brownian bias: std of the random step per control step (m/s)."""
    brownian_period_s: Annotated[float, _SECONDS] = 10.0
    """Brownian bias: it restarts from 0 every this many seconds."""
    # delay: joint commands applied ``action_delay_s`` late (exact to the physics step).
    action_delay_s: Annotated[float, Real(0.0, 1.0)] = 0.0
    """joint commands applied this late (s, exact to the physics step); with
    ``action_delay_max_s`` the lower end of a per-episode range."""
    action_delay_max_s: Annotated[float | None, Maybe(Real(0.0, 1.0))] = None
    """each world's delay drawn at every episode reset in [action_delay_s, this] (s, whole
    physics steps, uniform over them; None: every world delayed by action_delay_s)."""
    # push: a random xy base velocity U(-push_velocity, push_velocity) per axis, added to
    # MuJoCo's qvel first at a time U(push_first_s) into each episode (so every evaluation
    # episode longer than push_first_s[1] meets one), then every push_interval_s.
    push_interval_s: Annotated[float, Real(0.0, 1e6)] = 0.0
    """seconds between pushes after the first (0: no pushes); with ``push_interval_max_s``
    the lower end of a range."""
    push_interval_max_s: Annotated[float | None, Maybe(Real(0.0, 1e6))] = None
    """each interval after a push drawn in [push_interval_s, this] (s, whole control steps;
    None: every push_interval_s)."""
    push_velocity: Annotated[float, Real(0.0, 10.0)] = 0.0
    """push: xy base velocity U(-v, v) per axis added to MuJoCo's qvel (m/s)."""
    push_first_s: Annotated[tuple[float, float], Pair(Real(0.0, 1e6))] = (0.25, 1.75)
    """the first push comes at a time drawn in this range into each episode (s)."""
    # friction: per-world sliding friction of every geom drawn from this range at construction.
    friction_range: Annotated[
        tuple[float, float] | None, Maybe(Pair(Real(0.0, 5.0, lo_open=True)))
    ] = None
    """per-world sliding friction of every geom drawn in this range (None: off)."""
    # jitter: with this probability the actor sees an observation 1..jitter_max_lag steps old.
    jitter_prob: Annotated[float, Real(0.0, 1.0)] = 0.0
    """probability that the actor sees an old observation, in [0, 1]."""
    jitter_max_lag: Annotated[int, Int(1, 100)] = 3
    """an old observation is 1..jitter_max_lag control steps old."""
    # gain: PD stiffness range replacing the training randomisation.
    kp_range: Annotated[tuple[float, float] | None, Maybe(Pair(Real(0.0, 500.0)))] = None
    """PD stiffness range replacing the training randomisation (None: off)."""
    kd_range: Annotated[tuple[float, float] | None, Maybe(Pair(Real(0.0, 50.0)))] = None
    """PD damping range replacing the training randomisation (None: off)."""
    # model mismatch (beyond the paper), each drawn per world at construction:
    # passive damping of the 12 leg joints (N m s/rad; training: SimConfig.joint_damping 0.1)
    joint_damping_range: Annotated[tuple[float, float] | None, Maybe(Pair(Real(0.0, 20.0)))] = None
    """passive damping of the leg joints drawn per world (N m s/rad; None: off)."""
    # mass added to the trunk (kg; the trunk is 6.921 kg, the robot 15.2 kg)
    trunk_mass_add_range: Annotated[tuple[float, float] | None, Maybe(Pair(Real(-5.0, 20.0)))] = (
        None
    )
    """mass added to the trunk, drawn per world (kg; None: off)."""
    # motor strength: saturation, effort limit and back-EMF scaled by this factor
    motor_strength_range: Annotated[
        tuple[float, float] | None, Maybe(Pair(Real(0.0, 3.0, lo_open=True)))
    ] = None
    """factor on motor saturation, effort limit and back-EMF per world (None: off)."""
    # the feet's sliding friction only (the foot-ground coefficient; nominal 0.8)
    foot_friction_range: Annotated[
        tuple[float, float] | None, Maybe(Pair(Real(0.0, 5.0, lo_open=True)))
    ] = None
    """the feet's sliding friction drawn per world (None: off)."""

    def cross_checks(self, flag) -> None:
        """A range's upper end is not below its lower end (``flag(name)`` names a field)."""
        for lo, hi in (
            ("action_delay_s", "action_delay_max_s"),
            ("push_interval_s", "push_interval_max_s"),
        ):
            top = getattr(self, hi)
            if top is not None and top < getattr(self, lo):
                raise ValueError(
                    f"{flag(hi)} must be at least {flag(lo)} ({getattr(self, lo)}), got {top}"
                )
        if self.push_interval_max_s is not None and self.push_interval_s <= 0:
            raise ValueError(
                f"{flag('push_interval_max_s')} needs {flag('push_interval_s')} > 0 (the "
                f"shortest interval), got {self.push_interval_s}"
            )


#: Training-time perturbations a policy can learn to prevent (docs/risk.md,
#: 'Training under perturbations'), on top of the paper's randomisation. Each is strictly
#: milder than the evaluation world of its kind, so those worlds stay beyond the training
#: distribution: pushes of U(-0.5, 0.5) m/s per axis every 4 s, the first 1-4 s into an
#: episode (the push world: U(-1, 1) every 5 s, the first at 0.25-1.75 s); joint commands
#: 0.02 s late (the delay world: 0.05 s); the sliding friction of every geom drawn per world in
#: [0.5, 1.0] (the friction world: [0.3, 0.7]; nominal 0.8 at the feet). Use it as
#: ``replace(cfg, perturbations=TRAINING_PERTURBATIONS)`` (``riskloco study risk --train-dists
#: perturbed``), with PPO trained on the same distribution as the baseline.
TRAINING_PERTURBATIONS = PerturbationConfig(
    push_interval_s=4.0,
    push_velocity=0.5,
    push_first_s=(1.0, 4.0),
    action_delay_s=0.02,
    friction_range=(0.5, 1.0),
)

#: The training distribution of the alpha-conditioned study (issue 31, docs/risk.md), made
#: to hold the nominal world, which TRAINING_PERTURBATIONS leaves out (its fixed 20 ms delay
#: is in no evaluation world but the delay one): on top of the paper's randomisation, each
#: episode's joint commands are delayed by a whole number of physics steps drawn uniformly
#: in [0, 0.03] s (0 ms, the nominal worlds' delay, included; the delay world: 0.05 s); pushes
#: of U(-0.75, 0.75) m/s per axis, the first 1-8 s into an episode (never in the spawn's first
#: second), then every U(3, 8) s (the push world: U(-1, 1) every 5 s, the first at 0.25-1.75
#: s); the sliding friction of every geom drawn per world in [0.5, 1.0] (the friction world:
#: [0.3, 0.7]; nominal 0.8 at the feet). ``--env.scenario robust`` or ``study risk
#: --train-dists robust``.
ROBUST_TRAINING_PERTURBATIONS = PerturbationConfig(
    action_delay_s=0.0,
    action_delay_max_s=0.03,
    push_interval_s=3.0,
    push_interval_max_s=8.0,
    push_velocity=0.75,
    push_first_s=(1.0, 8.0),
    friction_range=(0.5, 1.0),
)


#: the names of :data:`riskloco.envs.scenarios.SCENARIOS`, in its order (that module builds on
#: this one and checks at import that the two agree: a new world is named in both)
SCENARIO_NAMES: tuple[str, ...] = (
    "nominal", "brownian", "delay", "rough", "push", "friction", "jitter", "gain", "incline",
    "damping", "mass", "motor", "foot_friction", "robust", "flat", "ramp", "grass",
)  # fmt: skip


@dataclass(frozen=True, repr=False)
class ScenarioName(Domain):
    """A scenario of :mod:`riskloco.envs.scenarios` (``riskloco scenarios``), or several
    joined with '+' (``push+friction``). The one rule of a scenario name: a config field
    declares it, and every command that takes names checks them with it
    (:func:`riskloco.envs.scenarios.check_scenario`)."""

    def ok(self, v: Any) -> bool:
        return isinstance(v, str) and all(p in SCENARIO_NAMES for p in v.split("+"))

    def culprit(self, v: Any) -> Any:
        bad = [p for p in v.split("+") if p not in SCENARIO_NAMES] if isinstance(v, str) else []
        return bad[0] if bad and bad[0] != v else None

    def describe(self) -> str:
        return (
            f"a known scenario (valid scenarios: {', '.join(SCENARIO_NAMES)}; combine with "
            "'+', e.g. 'push+friction')"
        )


SCENARIO = ScenarioName()
"""The domain of a scenario name."""


@dataclass(frozen=True)
class VelocityEnvConfig(Checked):
    """The Go2 velocity-tracking task (the paper's Problem Statement and Training Setup).

    ``id`` and ``robot`` are the task's (class attributes, not settings): a subclass per task
    (:class:`Go2EnvConfig`, :func:`robot_env_config`) names its robot, whose spec the env
    hands to the simulator."""

    id: ClassVar[str] = GO2_ENV_ID
    robot: ClassVar[str] = "go2"
    num_envs: Annotated[int, Int(1, 1 << 16)] = 1024
    """parallel MuJoCo worlds."""
    seed: Annotated[int, SEED] = 0
    """seed of the env's random stream (commands, resets, perturbations)."""
    sim: SimConfig = field(default_factory=SimConfig)
    episode_length_s: Annotated[float, _SECONDS] = 20.0
    """episode time-out (s); a time-out is a truncation, not a failure."""
    action_scale: Annotated[float, Real(0.0, 10.0, lo_open=True)] = 0.25
    """joint target = home pose + action_scale * action (rad per unit)."""
    clip_actions: Annotated[float, Real(0.0, 1e4, lo_open=True)] = 100.0
    """actions are clipped to [-clip_actions, clip_actions]."""
    noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)
    rewards: RewardsConfig = field(default_factory=RewardsConfig)
    commands: CommandsConfig = field(default_factory=CommandsConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    perturbations: PerturbationConfig = field(default_factory=PerturbationConfig)
    scenario: Annotated[str, SCENARIO] = "nominal"
    """named perturbation preset applied on top (`riskloco scenarios`; '+' combines); checked
    when the config is built; :func:`riskloco.envs.scenarios.apply_scenario` gives its values."""

    @property
    def control_dt(self) -> float:
        return self.sim.dt * self.sim.decimation

    @property
    def max_episode_steps(self) -> int:
        return max(1, int(round(self.episode_length_s / self.control_dt)))

    def validate(self, prefix: str = "") -> None:
        """Raise ``ValueError`` naming the offending value and what is allowed: every field
        of the tree against the domain it declares (named ``prefix`` + its dotted path)."""
        check_tree(self, prefix)


#: parallel worlds of a robot task's training env
_NUM_ENVS = Int(1, 1 << 16)


@dataclass(frozen=True)
class RobotEnvConfig(VelocityEnvConfig):
    """A robot's velocity-tracking task as ``riskloco train`` takes it: the MDP of
    :class:`VelocityEnvConfig` with the training defaults (2048 worlds) and the seed set from
    the run's one seed."""

    num_envs: Annotated[int, _NUM_ENVS] = 2048
    """parallel MuJoCo worlds (the paper trains with 2048)."""
    seed: Annotated[tyro.conf.Suppress[int], SEED] = 0
    """not a flag: set from the run's one seed (--seed) by TrainConfig."""

    def make(self, seed: int) -> Any:
        """Build the env (seeded with ``seed``), as its task builds it."""
        cfg = replace(self, seed=int(seed))
        return get_task(self.id).make(self.num_envs, int(seed), cfg=cfg, variant=None)


@dataclass(frozen=True)
class Go2EnvConfig(RobotEnvConfig):
    """riskloco/Go2Velocity-v0: the Go2 velocity-tracking task on MuJoCo (every field of
    riskloco.envs.config.VelocityEnvConfig: --env.scenario, --env.sim.variant, rewards, ...)."""

    id: ClassVar[str] = GO2_ENV_ID
    robot: ClassVar[str] = "go2"


@cache
def robot_env_config(task_id: str, robot: str) -> type:
    """The env config class of robot ``robot``'s velocity task ``task_id``: a
    :class:`RobotEnvConfig` whose simulator defaults are the robot's (its motor model, foot
    friction and fast-variant iterations, from its :class:`~riskloco.robots.spec.RobotSpec`).
    One class per task (cached), named after the robot (``Go1EnvConfig``)."""
    spec = get_robot(robot)
    sim = SimConfig(
        motor=spec.motor, foot_friction=spec.foot_friction, fast_iterations=spec.fast_iterations
    )
    name = f"{robot[:1].upper()}{robot[1:]}EnvConfig"
    ns = {
        "__module__": __name__,
        "__qualname__": name,
        "__doc__": f"{task_id}: the {robot} velocity-tracking task on MuJoCo (every field of "
        "riskloco.envs.config.VelocityEnvConfig; the simulator's defaults are the robot's).",
        "__annotations__": {"sim": SimConfig},
        "id": task_id,
        "robot": robot,
        "sim": field(default_factory=lambda: sim),
    }
    return dataclass(frozen=True)(type(name, (RobotEnvConfig,), ns))


def evaluation_config(
    num_envs: int,
    *,
    seed: int = 0,
    variant: str = "fast",
    scenario: str = "nominal",
    episode_length_s: float | None = None,
    scripted_commands: bool = False,
    base: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The training MDP set up for evaluation: ``num_envs`` worlds on the ``variant``
    contacts in ``scenario``, commands over the full range (no curriculum).

    ``episode_length_s`` replaces the time-out when given. ``scripted_commands``: commands
    never resample and every robot starts at the origin facing +x, for tasks that write the
    commands themselves each step (:meth:`VelocityEnv.set_commands`).
    """
    from dataclasses import replace

    cfg = base or VelocityEnvConfig()
    commands = replace(cfg.commands, curriculum=False)
    randomization = cfg.randomization
    if scripted_commands:
        commands = replace(commands, resample_s=1e9)
        randomization = replace(randomization, yaw_range=(0.0, 0.0), xy_range=0.0)
    return replace(
        cfg,
        num_envs=num_envs,
        seed=seed,
        scenario=scenario,
        episode_length_s=cfg.episode_length_s if episode_length_s is None else episode_length_s,
        sim=replace(cfg.sim, variant=variant),
        commands=commands,
        randomization=randomization,
    )


__all__ = [
    "CommandsConfig",
    "Go2EnvConfig",
    "RobotEnvConfig",
    "robot_env_config",
    "ObservationNoiseConfig",
    "PerturbationConfig",
    "REWARD_TERM_NAMES",
    "RandomizationConfig",
    "ROBUST_TRAINING_PERTURBATIONS",
    "RewardsConfig",
    "SceneConfig",
    "TRAINING_PERTURBATIONS",
    "TerminationConfig",
    "VelocityEnvConfig",
    "evaluation_config",
]

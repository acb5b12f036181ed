"""Named environment variants: the training distribution and the paper's eight
out-of-distribution environments ("Environment Description" table), the scenes of the
hardware study rebuilt in simulation, and model-mismatch worlds beyond the paper (joint
damping, trunk mass, motor strength, foot friction) to check a policy's sensitivity before
hardware. The parameters the paper leaves open are recorded in docs/scenarios.md.

A scenario is a function of a :class:`VelocityEnvConfig` returning a new config; scenarios
compose with ``+`` in a name (``"push+friction"``). Select one everywhere with
``--scenario NAME``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from riskloco.envs.config import (
    ROBUST_TRAINING_PERTURBATIONS,
    SCENARIO_NAMES,
    PerturbationConfig,
    VelocityEnvConfig,
)
from riskloco.sim import SceneConfig


def _perturb(cfg: VelocityEnvConfig, **kw) -> VelocityEnvConfig:
    return replace(cfg, perturbations=replace(cfg.perturbations, **kw))


def _scene(cfg: VelocityEnvConfig, **kw) -> VelocityEnvConfig:
    return replace(cfg, sim=replace(cfg.sim, scene=replace(cfg.sim.scene, **kw)))


def nominal(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """The training distribution: flat ground, the paper's randomisation."""
    return cfg


def brownian(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Brownian noise with drift 1e-3 (m/s per control step, each axis) added to the
    linear-velocity observation; step standard deviation 1e-2 m/s; the bias persists across
    episode resets and restarts every 10 s of each world's clock (random phase), so it
    averages 0.25 m/s of drift per axis and reaches 0.5 m/s."""
    return _perturb(cfg, brownian_drift=1e-3, brownian_sigma=1e-2, brownian_period_s=10.0)


def delay(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Joint commands delayed by 0.05 s (10 physics steps: 2.5 control steps at 50 Hz)."""
    return _perturb(cfg, action_delay_s=0.05)


def rough(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Rough terrain (heightfield) with a maximum height difference of 10 cm."""
    return _scene(cfg, kind="rough", rough_max_height=0.10)


def push(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """A random xy base velocity, uniform in [-1, 1] m/s per axis (mean magnitude 0.77 m/s),
    added every 5 s, the first at U(0.25, 1.75) s into each episode (so every 2 s
    evaluation episode meets one)."""
    return _perturb(cfg, push_interval_s=5.0, push_velocity=1.0, push_first_s=(0.25, 1.75))


def friction(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Friction coefficient of every world drawn uniformly in [0.3, 0.7] (MuJoCo has one
    Coulomb coefficient per contact; the paper's 'static friction' maps onto it)."""
    return _perturb(cfg, friction_range=(0.3, 0.7))


def jitter(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """With probability 0.6 the observation is replaced by one 1 to 3 control steps old."""
    return _perturb(cfg, jitter_prob=0.6, jitter_max_lag=3)


def gain(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """PD stiffness drawn per world in [10, 50] at reset (damping as in training)."""
    return _perturb(cfg, kp_range=(10.0, 50.0))


def incline(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """The ground plane tilted by 20 degrees."""
    return _scene(cfg, kind="incline", incline_deg=20.0)


def damping(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Model mismatch: passive leg-joint damping per world in [0.1, 2.0] N m s/rad (training
    0.1; Unitree's description gives 2.0; gearbox friction and a cold robot raise it)."""
    return _perturb(cfg, joint_damping_range=(0.1, 2.0))


def mass(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Model mismatch: a payload of -1 to +3 kg per world added to the 6.9 kg trunk (Isaac
    Lab's Go2 rough-terrain randomisation range)."""
    return _perturb(cfg, trunk_mass_add_range=(-1.0, 3.0))


def motor(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Model mismatch: motor strength (saturation and effort limit) scaled per world by
    [0.7, 1.0] (a worn motor, a low battery)."""
    return _perturb(cfg, motor_strength_range=(0.7, 1.0))


def foot_friction(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Model mismatch: the feet's friction per world in [0.4, 1.2] (nominal 0.8; worn or
    new rubber, dust, wet floors); other contacts keep theirs."""
    return _perturb(cfg, foot_friction_range=(0.4, 1.2))


def robust(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Training distribution 'robust' (not an evaluation world): per-episode command delay
    U{0..30 ms}, pushes U(-0.75, 0.75) m/s every U(3, 8) s (never in the first second),
    friction U[0.5, 1.0] per world; it holds the nominal world (ROBUST_TRAINING_PERTURBATIONS)."""
    r = ROBUST_TRAINING_PERTURBATIONS
    return _perturb(
        cfg,
        action_delay_s=r.action_delay_s,
        action_delay_max_s=r.action_delay_max_s,
        push_interval_s=r.push_interval_s,
        push_interval_max_s=r.push_interval_max_s,
        push_velocity=r.push_velocity,
        push_first_s=r.push_first_s,
        friction_range=r.friction_range,
    )


def flat_scene(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Hardware study 'flat': flat ground, no disturbance."""
    return cfg


def ramp_scene(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Hardware study 'ramp': an unseen ramp (up, plateau, down) ahead of the robot."""
    return _scene(cfg, kind="ramp")


def grass_scene(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Hardware study 'grass': soft ground with hidden 11 cm obstacles."""
    return _scene(cfg, kind="grass")


SCENARIOS: dict[str, Callable[[VelocityEnvConfig], VelocityEnvConfig]] = {
    "nominal": nominal,
    "brownian": brownian,
    "delay": delay,
    "rough": rough,
    "push": push,
    "friction": friction,
    "jitter": jitter,
    "gain": gain,
    "incline": incline,
    "damping": damping,
    "mass": mass,
    "motor": motor,
    "foot_friction": foot_friction,
    "robust": robust,
    "flat": flat_scene,
    "ramp": ramp_scene,
    "grass": grass_scene,
}

#: The paper's eight out-of-distribution environments, in its order.
PAPER_SCENARIOS: tuple[str, ...] = (
    "brownian",
    "delay",
    "rough",
    "push",
    "friction",
    "jitter",
    "gain",
    "incline",
)
HARDWARE_SCENES: tuple[str, ...] = ("flat", "ramp", "grass")
#: Model-mismatch worlds (beyond the paper).
MISMATCH_SCENARIOS: tuple[str, ...] = ("damping", "mass", "motor", "foot_friction")


def parse_scenarios(spec: str | list[str] | tuple[str, ...]) -> list[str]:
    """``"all"`` -> nominal + the paper's eight; a comma list is validated name by name."""
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for name in (n.strip() for n in names):
        if name == "all":
            out.extend(["nominal", *PAPER_SCENARIOS])
        elif name == "paper":
            out.extend(PAPER_SCENARIOS)
        elif name == "hardware":
            out.extend(HARDWARE_SCENES)
        elif name == "mismatch":
            out.extend(MISMATCH_SCENARIOS)
        elif name:
            check_scenario(name)
            out.append(name)
    return list(dict.fromkeys(out))


if tuple(SCENARIOS) != SCENARIO_NAMES:  # the domain's list (riskloco.envs.config) and this one
    raise RuntimeError(
        "riskloco.envs.config.SCENARIO_NAMES must list SCENARIOS' names in order: "
        f"{tuple(SCENARIOS)} != {SCENARIO_NAMES}"
    )


def check_scenario(name: str, label: str = "scenario") -> None:
    """:class:`~riskloco.domains.DomainError` (a ``ValueError``) naming ``label`` unless
    ``name`` is in :data:`riskloco.envs.config.SCENARIO` (a scenario, or several joined with
    '+'), for names that enter without a config field (a command's list, a study's scenes)."""
    from riskloco.domains import check_value
    from riskloco.envs.config import SCENARIO

    check_value(label, SCENARIO, name)


def apply_scenario(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Apply the scenario named in ``cfg.scenario`` (checked by the config's domain when it
    was built). Scenarios set absolute values, so applying one twice gives the same config."""
    out = cfg
    for part in cfg.scenario.split("+"):
        out = SCENARIOS[part](out)
    return out


def world_config(cfg: VelocityEnvConfig, name: str) -> VelocityEnvConfig:
    """The evaluation world ``name`` (a scenario) of a robot's velocity task: ``cfg`` with
    that scenario named (its domain checks the name), resolved when the env is built (the
    robot tasks' ``world``)."""
    return replace(cfg, scenario=name)


def train_config(cfg: VelocityEnvConfig, dist: str) -> VelocityEnvConfig:
    """Training distribution ``dist`` of a robot's velocity task (the robot tasks'
    ``train_dist``): 'perturbed' adds :data:`riskloco.envs.config.TRAINING_PERTURBATIONS`,
    'robust' :data:`riskloco.envs.config.ROBUST_TRAINING_PERTURBATIONS` (their own block
    replaces the config's, all off by default); 'nominal' is ``cfg``."""
    from riskloco.envs.config import ROBUST_TRAINING_PERTURBATIONS, TRAINING_PERTURBATIONS

    if dist == "nominal":
        return cfg
    if dist == "robust":
        return replace(cfg, perturbations=ROBUST_TRAINING_PERTURBATIONS)
    if dist != "perturbed":
        raise ValueError(
            f"unknown training distribution {dist!r}; valid: nominal, perturbed, robust"
        )
    return replace(cfg, perturbations=TRAINING_PERTURBATIONS)


def describe(name: str) -> str:
    check_scenario(name)
    return " + ".join((SCENARIOS[p].__doc__ or "").strip().split("\n")[0] for p in name.split("+"))


__all__ = [
    "world_config",
    "train_config",
    "HARDWARE_SCENES",
    "MISMATCH_SCENARIOS",
    "PAPER_SCENARIOS",
    "SCENARIOS",
    "PerturbationConfig",
    "SceneConfig",
    "apply_scenario",
    "check_scenario",
    "describe",
    "parse_scenarios",
]

"""Named environment variants: the training distribution and the paper's eight
out-of-distribution environments ("Environment Description" table), plus the scenes of the
hardware study rebuilt in simulation.

A scenario is a function of a :class:`VelocityEnvConfig` returning a new config; scenarios
compose with ``+`` in a name (``"push+friction"``). Select one everywhere with
``--scenario NAME``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from riskloco.envs.config import PerturbationConfig, VelocityEnvConfig
from riskloco.sim import SceneConfig


def _perturb(cfg: VelocityEnvConfig, **kw) -> VelocityEnvConfig:
    return replace(cfg, perturbations=replace(cfg.perturbations, **kw))


def _scene(cfg: VelocityEnvConfig, **kw) -> VelocityEnvConfig:
    return replace(cfg, sim=replace(cfg.sim, scene=replace(cfg.sim.scene, **kw)))


def nominal(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """The training distribution: flat ground, the paper's randomisation."""
    return cfg


def brownian(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Brownian noise with drift 1e-3 (per control step) added to the linear-velocity
    observation; the random walk's step standard deviation is 1e-2 (m/s per step)."""
    return _perturb(cfg, brownian_drift=1e-3, brownian_sigma=1e-2)


def delay(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Joint commands delayed by 0.05 s (10 physics steps: 2.5 control steps at 50 Hz)."""
    return _perturb(cfg, action_delay_s=0.05)


def rough(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Rough terrain (heightfield) with a maximum height difference of 10 cm."""
    return _scene(cfg, kind="rough", rough_max_height=0.10)


def push(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """A random xy base velocity, uniform in [-1, 1] m/s per axis, added every 5 s."""
    return _perturb(cfg, push_interval_s=5.0, push_velocity=1.0)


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
        elif name:
            check_scenario(name)
            out.append(name)
    return list(dict.fromkeys(out))


def check_scenario(name: str) -> None:
    for part in name.split("+"):
        if part not in SCENARIOS:
            raise ValueError(
                f"unknown scenario {part!r}; valid scenarios: {', '.join(SCENARIOS)} "
                "(combine with '+', e.g. 'push+friction'; 'all' = nominal + the paper's eight)"
            )


def apply_scenario(cfg: VelocityEnvConfig) -> VelocityEnvConfig:
    """Apply the scenario named in ``cfg.scenario``. Scenarios set absolute values, so
    applying one twice gives the same config."""
    check_scenario(cfg.scenario)
    out = cfg
    for part in cfg.scenario.split("+"):
        out = SCENARIOS[part](out)
    return out


def describe(name: str) -> str:
    check_scenario(name)
    return " + ".join((SCENARIOS[p].__doc__ or "").strip().split("\n")[0] for p in name.split("+"))


__all__ = [
    "HARDWARE_SCENES",
    "PAPER_SCENARIOS",
    "SCENARIOS",
    "PerturbationConfig",
    "SceneConfig",
    "apply_scenario",
    "check_scenario",
    "describe",
    "parse_scenarios",
]

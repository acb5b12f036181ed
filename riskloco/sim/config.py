"""Configuration of the batched simulator and its scenes (frozen dataclasses, checked at
construction)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Annotated, Any

from riskloco.domains import SEED, Checked, Each, Int, Maybe, OneOf, Real, Text
from riskloco.robots.go2 import FAST_ITERATIONS, FOOT_FRICTION, VARIANTS, MotorConfig

SCENE_KINDS = ("plane", "rough", "incline", "ramp", "grass")

KP_RANGE = (0.0, 500.0)  # kp in (0, 500]
KD_RANGE = (0.0, 50.0)  # kd in [0, 50]


def check_gains(kp, kd) -> None:
    """Raise ValueError unless every kp is in (0, 500] and every kd in [0, 50]."""
    import numpy as np

    kp = np.asarray(kp, dtype=np.float64)
    kd = np.asarray(kd, dtype=np.float64)
    if not np.all(np.isfinite(kp)) or np.any(kp <= KP_RANGE[0]) or np.any(kp > KP_RANGE[1]):
        raise ValueError(
            f"kp must lie in ({KP_RANGE[0]:g}, {KP_RANGE[1]:g}] N m/rad, got values in "
            f"[{kp.min():g}, {kp.max():g}]"
        )
    if not np.all(np.isfinite(kd)) or np.any(kd < KD_RANGE[0]) or np.any(kd > KD_RANGE[1]):
        raise ValueError(
            f"kd must lie in [{KD_RANGE[0]:g}, {KD_RANGE[1]:g}] N m s/rad, got values in "
            f"[{kd.min():g}, {kd.max():g}]"
        )


@dataclass(frozen=True, repr=False)
class DeviceName(Text):
    """A torch device name: ``cpu``, ``cuda`` or ``cuda:N`` (whether the machine has it is
    checked where the device is used: :func:`riskloco.sim.engine.resolve_device`). A kind of
    :class:`~riskloco.domains.Text`: every text it refuses, this refuses too."""

    def ok(self, v: Any) -> bool:
        return isinstance(v, str) and re.fullmatch(r"cpu|cuda(:[0-9]+)?", v) is not None

    def describe(self) -> str:
        return "cpu, cuda or cuda:N"


DEVICE = DeviceName()
"""The one device-name domain (the engine's and the learner's devices)."""
ENGINE_BACKENDS = ("mujoco", "warp")

_LENGTH = Real(0.0, 1000.0, lo_open=True)
_SOLREF = Each(Real(0.0, 10.0, lo_open=True), n=2)
_SOLIMP = Each(Real(0.0, 1.0, lo_open=True), n=3)


@dataclass(frozen=True)
class SceneConfig(Checked):
    """The terrain every world of a batch shares (each world is its own MuJoCo world, so all
    worlds see the same terrain; vary the spawn xy per world to vary what a robot meets).

    kind: one of ``plane`` (default), ``rough``, ``incline``, ``ramp``, ``grass``.
    seed: fixes the random parts (rough heights, grass obstacles).
    friction: sliding friction of the terrain (``BatchSim.set_friction`` overrides it per
      world).
    rough_*: heightfield of ``rough_size`` (m, full x and y extent) with cells of
      ``rough_cell`` m and heights uniform in [0, ``rough_max_height``] (the largest height
      difference anywhere is ``rough_max_height``).
    incline_deg: the ground plane tilted about y, rising along +x.
    ramp_*: flat approach to ``ramp_start`` (m along x), a ramp up of ``ramp_length`` m at
      ``ramp_deg``, a plateau of ``plateau_length`` m, the same ramp down; ``ramp_width``
      across.
    grass_*: a soft ground (``grass_solref``, ``grass_solimp``) with ``obstacle_count``
      hidden obstacles ``obstacle_height`` m tall (soft soccer cones approximated by
      half-buried ellipsoids of base radius ``obstacle_radius``, compliant: contact
      ``obstacle_solref`` / ``obstacle_solimp``) scattered uniformly in
      ``obstacle_area`` = (x_min, x_max, y_min, y_max).
    """

    kind: Annotated[str, OneOf(SCENE_KINDS)] = "plane"
    """terrain: plane, rough, incline, ramp or grass."""
    seed: Annotated[int, SEED] = 0
    """fixes the random parts (rough heights, grass obstacles)."""
    friction: Annotated[float, Real(0.0, 10.0, lo_open=True)] = 1.0
    """sliding friction of the terrain (BatchSim.set_friction overrides it per world)."""
    rough_max_height: Annotated[float, Real(0.0, 2.0)] = 0.10
    """rough: heights uniform in [0, this] (m)."""
    rough_size: Annotated[tuple[float, float], Each(_LENGTH, n=2)] = (16.0, 16.0)
    """rough: full x and y extent of the heightfield (m)."""
    rough_cell: Annotated[float, Real(0.0, 10.0, lo_open=True)] = 0.1
    """rough: cell size of the heightfield (m)."""
    incline_deg: Annotated[float, Real(-60.0, 60.0, lo_open=True, hi_open=True)] = 20.0
    """incline: the ground tilted about y, rising along +x (degrees)."""
    ramp_deg: Annotated[float, Real(0.0, 60.0, lo_open=True, hi_open=True)] = 15.0
    """ramp: slope of the ramp up and down (degrees)."""
    ramp_length: Annotated[float, _LENGTH] = 1.5
    """ramp: length of each slope (m)."""
    ramp_start: Annotated[float, Real(0.0, 1000.0)] = 1.0
    """ramp: flat approach before the ramp (m along x)."""
    plateau_length: Annotated[float, Real(0.0, 1000.0)] = 1.5
    """ramp: length of the plateau between the slopes (m)."""
    ramp_width: Annotated[float, _LENGTH] = 2.0
    """ramp: width across (m)."""
    grass_solref: Annotated[tuple[float, float], _SOLREF] = (0.05, 1.0)
    """grass: MuJoCo solref of the soft ground."""
    grass_solimp: Annotated[tuple[float, float, float], _SOLIMP] = (0.5, 0.95, 0.02)
    """grass: MuJoCo solimp of the soft ground."""
    obstacle_count: Annotated[int, Int(0, 10_000)] = 40
    """grass: hidden obstacles (soft cones) scattered in obstacle_area."""
    obstacle_height: Annotated[float, Real(0.0, 10.0, lo_open=True)] = 0.11
    """grass: obstacle height (m)."""
    obstacle_radius: Annotated[float, Real(0.0, 10.0, lo_open=True)] = 0.06
    """grass: obstacle base radius (m)."""
    obstacle_solref: Annotated[tuple[float, float], _SOLREF] = (0.04, 1.0)
    """grass: MuJoCo solref of the compliant obstacles."""
    obstacle_solimp: Annotated[tuple[float, float, float], _SOLIMP] = (0.4, 0.9, 0.03)
    """grass: MuJoCo solimp of the compliant obstacles."""
    obstacle_area: Annotated[
        tuple[float, float, float, float], Each(Real(-1000.0, 1000.0), n=4)
    ] = (1.0, 8.0, -2.0, 2.0)
    """grass: (x_min, x_max, y_min, y_max) of the obstacles (m)."""

    def cross_checks(self, flag: Any) -> None:
        """The rules between fields (``flag(name)`` names a field)."""
        if not min(self.rough_size) > 2 * self.rough_cell:
            raise ValueError(
                f"{flag('rough_size')} must span at least 2 cells of {flag('rough_cell')}, "
                f"got {self.rough_size} and {self.rough_cell}"
            )
        x0, x1, y0, y1 = self.obstacle_area
        if not (x1 > x0 and y1 > y0):
            raise ValueError(
                f"{flag('obstacle_area')} must be (x_min, x_max, y_min, y_max) with x_min < "
                f"x_max and y_min < y_max, got {self.obstacle_area}"
            )

    @property
    def ramp_height(self) -> float:
        return self.ramp_length * math.sin(math.radians(self.ramp_deg))


@dataclass(frozen=True)
class SimConfig(Checked):
    """The batched simulator.

    variant: Go2 contact variant, ``fast`` or ``accurate`` (see riskloco.robots.go2).
    dt: physics step (s); decimation: physics steps per control step.
    nthread: worker threads (None: os.cpu_count()).
    kp, kd: initial PD gains of every world (``BatchSim.set_pd_gains`` sets them per world).
    joint_damping, joint_frictionloss: passive terms of the leg joints.
    foot_condim: contact dimensionality of the feet in the fast variant (3 or 6).
    foot_friction: the feet's sliding friction; feet have geom priority, so it is the
      foot-ground coefficient (riskloco.robots.go2.FOOT_FRICTION: 0.8, Isaac Lab's static).
    motor: the DC-motor torque-speed model (riskloco.robots.go2.MotorConfig), on by default.
    fast_iterations: solver iterations of the fast variant (measured choice:
      riskloco.robots.go2.FAST_ITERATIONS).
    warmstart: keep each world's solver warm start between control steps (measured faster;
      False zeroes it before every control step, for the benchmark).
    backend: the engine (riskloco.sim.engine): ``mujoco`` (mujoco.batch, CPU, the default)
      or ``warp`` (MuJoCo Warp, float32; needs ``pip install riskloco[warp]``).
    device: where the engine runs and the env's tensors live: ``cpu`` or ``cuda[:N]``
      (``cuda`` with the warp backend only).
    nconmax, njmax: the warp engine's contact and constraint buffers per world (None: sized
      from the variant and scene, see riskloco.sim.warp); an overflow ends that world's
      episode (SimFrame.diverged).
    graph: the warp engine captures the decimation loop once and replays it (a CUDA graph on a
      GPU, Warp's recorded launches on its CPU device); False launches every kernel.
    """

    variant: Annotated[str, OneOf(VARIANTS)] = "fast"
    """Go2 contact variant: fast or accurate (see riskloco.robots.go2)."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    dt: Annotated[float, Real(0.0, 0.1, lo_open=True)] = 0.005
    """physics step (s)."""
    decimation: Annotated[int, Int(1, 1000)] = 4
    """physics steps per control step."""
    nthread: Annotated[int | None, Maybe(Int(1, 1024))] = None
    """worker threads of the batch rollout (None: os.cpu_count())."""
    kp: Annotated[float, Real(KP_RANGE[0], KP_RANGE[1], lo_open=True)] = 25.0
    """initial PD stiffness of every world (N m/rad)."""
    kd: Annotated[float, Real(KD_RANGE[0], KD_RANGE[1])] = 0.5
    """initial PD damping of every world (N m s/rad)."""
    joint_damping: Annotated[float, Real(0.0, 100.0)] = 0.1
    """passive damping of the leg joints (N m s/rad)."""
    joint_frictionloss: Annotated[float, Real(0.0, 100.0)] = 0.2
    """passive friction loss of the leg joints (N m)."""
    foot_condim: Annotated[int, OneOf((3, 6))] = 3
    """contact dimensionality of the feet in the fast variant (3 or 6)."""
    foot_friction: Annotated[float, Real(0.0, 10.0, lo_open=True)] = FOOT_FRICTION
    """the feet's sliding friction (the foot-ground coefficient)."""
    motor: MotorConfig = field(default_factory=MotorConfig)
    fast_iterations: Annotated[int, Int(1, 1000)] = FAST_ITERATIONS
    """solver iterations of the fast variant."""
    warmstart: bool = True
    """keep each world's solver warm start between control steps."""
    backend: Annotated[str, OneOf(ENGINE_BACKENDS)] = "mujoco"
    """engine: mujoco (mujoco.batch, CPU) or warp (MuJoCo Warp; pip install riskloco[warp])."""
    device: Annotated[str, DEVICE] = "cpu"
    """engine device, where the env's tensors live: cpu, cuda or cuda:N (cuda: warp only)."""
    nconmax: Annotated[int | None, Maybe(Int(1, 100_000))] = None
    """warp: contacts per world (None: sized from the variant and scene)."""
    njmax: Annotated[int | None, Maybe(Int(1, 100_000))] = None
    """warp: constraint rows per world (None: sized from the variant and scene)."""
    graph: bool = True
    """warp: capture the decimation loop once and replay it (a CUDA graph on a GPU)."""

    def __post_init__(self) -> None:
        super().__post_init__()  # the fields' domains
        if not isinstance(self.motor, MotorConfig):
            raise TypeError(f"motor must be a MotorConfig, got {type(self.motor).__name__}")
        if not isinstance(self.scene, SceneConfig):
            raise TypeError(f"scene must be a SceneConfig, got {type(self.scene).__name__}")

    @property
    def control_dt(self) -> float:
        return self.dt * self.decimation

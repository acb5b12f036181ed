"""Terrain builders (MjSpec edits) and the matching ground-height functions.

Every world of a batch is its own MuJoCo world on one model, so every world gets the same
terrain; to vary what the robots meet, vary the spawn xy per world (``BatchSim.spawn_height``
gives the base height to spawn at for any xy).

Kinds (``SceneConfig.kind``):
  plane    flat ground at z = 0.
  rough    heightfield, heights uniform in [0, rough_max_height] on cells of rough_cell m,
           deterministic from the seed; the robot's own origin (0, 0) lies in it.
  incline  the ground plane tilted by incline_deg about y, rising along +x: z = tan(a) x.
  ramp     flat approach, a ramp up (ramp_deg, ramp_length), a plateau, a ramp down, built
           from boxes on the ground plane, along +x, ramp_width wide, centred on y = 0.
  grass    a soft ground (geom priority 2: its solref/solimp and friction set the contact) with
           hidden obstacles obstacle_height tall (soft soccer cones: half-buried ellipsoids,
           compliant through obstacle_solref / obstacle_solimp, priority 2), scattered in
           obstacle_area, deterministic from the seed. The fast variant's shin spheres
           collide with them (riskloco.robots.spec.OBSTACLE_BIT), as the accurate variant's
           calf cylinders do.

Terrain geoms use contype=1/conaffinity=2 (the robot: 2/1), so they collide with the robot
only.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from riskloco.robots.spec import OBSTACLE_BIT, TERRAIN_CONAFFINITY, TERRAIN_CONTYPE
from riskloco.sim.config import SceneConfig

__all__ = ["build_scene", "ground_height", "rough_heights", "obstacle_positions", "TERRAIN_PREFIX"]

TERRAIN_PREFIX = "terrain"
"""Every terrain geom's name starts with this."""

_GROUND_FRICTION_TORSION_ROLL = (0.005, 0.0001)


def _add_visuals(spec: mujoco.MjSpec) -> tuple[str, str]:
    """Sky, light and ground materials (rendering only; no effect on physics)."""
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.1, 0.15, 0.25],
        width=32,
        height=32,
    )
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.35, 0.38, 0.42],
        rgb2=[0.25, 0.27, 0.3],
        width=64,
        height=64,
    )
    ground = spec.add_material(name="ground_mat", texrepeat=[8, 8], reflectance=0.05)
    ground.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    grass = spec.add_material(name="grass_mat", rgba=[0.3, 0.55, 0.2, 1.0])
    spec.worldbody.add_light(
        name="sun",
        pos=[0, 0, 6],
        dir=[0.2, 0.3, -1],
        diffuse=[0.7, 0.7, 0.7],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=True,
    )
    return ground.name, grass.name


SOFT_PRIORITY = 2
"""Geom priority of soft terrain (grass): above the feet's (riskloco.robots.spec.FOOT_PRIORITY),
so a contact with grass takes the grass's solref/solimp and friction."""


def _terrain_geom(
    spec: mujoco.MjSpec, name: str, friction: float, contype: int = TERRAIN_CONTYPE, **kw
) -> mujoco.MjsGeom:
    return spec.worldbody.add_geom(
        name=f"{TERRAIN_PREFIX}_{name}",
        contype=contype,
        conaffinity=TERRAIN_CONAFFINITY,
        condim=3,
        friction=[friction, *_GROUND_FRICTION_TORSION_ROLL],
        **kw,
    )


@functools.lru_cache(maxsize=16)
def rough_heights(cfg: SceneConfig) -> np.ndarray:
    """Heights [nrow (y), ncol (x)] in metres of the rough heightfield (row 0 at y = -y_half)."""
    nx = int(round(cfg.rough_size[0] / cfg.rough_cell)) + 1
    ny = int(round(cfg.rough_size[1] / cfg.rough_cell)) + 1
    rng = np.random.default_rng(cfg.seed)
    h = rng.uniform(0.0, cfg.rough_max_height, size=(ny, nx))
    h.flags.writeable = False
    return h


@functools.lru_cache(maxsize=16)
def obstacle_positions(cfg: SceneConfig) -> np.ndarray:
    """xy [obstacle_count, 2] of the grass scene's hidden obstacles."""
    x0, x1, y0, y1 = cfg.obstacle_area
    rng = np.random.default_rng(cfg.seed)
    xy = np.stack(
        [rng.uniform(x0, x1, cfg.obstacle_count), rng.uniform(y0, y1, cfg.obstacle_count)], axis=1
    )
    xy.flags.writeable = False
    return xy


def _ramp_boxes(cfg: SceneConfig) -> list[tuple[list[float], list[float], list[float]]]:
    """(half sizes, centre, quat) of the up ramp, plateau and down ramp boxes."""
    a = math.radians(cfg.ramp_deg)
    t = 0.05  # half thickness
    L, P, W = cfg.ramp_length, cfg.plateau_length, cfg.ramp_width
    h = cfg.ramp_height
    x_top0 = cfg.ramp_start + L * math.cos(a)
    boxes = []
    # up ramp: top surface from (ramp_start, 0) to (x_top0, h); normal (-sin a, 0, cos a)
    cx, cz = cfg.ramp_start + 0.5 * L * math.cos(a), 0.5 * h
    quat_up = [math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0]
    boxes.append(([L / 2, W / 2, t], [cx + t * math.sin(a), 0.0, cz - t * math.cos(a)], quat_up))
    if P > 0:
        boxes.append(([P / 2, W / 2, h / 2], [x_top0 + P / 2, 0.0, h / 2], [1.0, 0.0, 0.0, 0.0]))
    x_down = x_top0 + P
    cx = x_down + 0.5 * L * math.cos(a)
    quat_dn = [math.cos(a / 2), 0.0, math.sin(a / 2), 0.0]
    boxes.append(([L / 2, W / 2, t], [cx - t * math.sin(a), 0.0, cz - t * math.cos(a)], quat_dn))
    return boxes


def build_scene(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    """Add the terrain of ``cfg`` (and sky, light, materials) to a robot spec, in place."""
    ground_mat, grass_mat = _add_visuals(spec)
    mu = cfg.friction
    plane = dict(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    if cfg.kind == "plane":
        _terrain_geom(spec, "ground", mu, material=ground_mat, **plane)
    elif cfg.kind == "incline":
        a = math.radians(cfg.incline_deg)
        # rotation about y by -a: the plane normal becomes (-sin a, 0, cos a)
        quat = [math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0]
        _terrain_geom(spec, "ground", mu, material=ground_mat, quat=quat, **plane)
    elif cfg.kind == "ramp":
        _terrain_geom(spec, "ground", mu, material=ground_mat, **plane)
        for i, (size, pos, quat) in enumerate(_ramp_boxes(cfg)):
            _terrain_geom(
                spec,
                f"ramp{i}",
                mu,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=size,
                pos=pos,
                quat=quat,
                rgba=[0.6, 0.55, 0.5, 1.0],
            )
    elif cfg.kind == "rough":
        h = rough_heights(cfg)
        ny, nx = h.shape
        top = max(cfg.rough_max_height, 1e-6)
        spec.add_hfield(
            name="rough",
            nrow=ny,
            ncol=nx,
            size=[cfg.rough_size[0] / 2, cfg.rough_size[1] / 2, top, 0.1],
            userdata=(h / top).ravel().tolist(),
        )
        _terrain_geom(
            spec,
            "rough",
            mu,
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname="rough",
            rgba=[0.5, 0.45, 0.4, 1.0],
        )
        # a plane below the field catches robots that walk off its edge
        _terrain_geom(spec, "ground", mu, material=ground_mat, **plane)
    elif cfg.kind == "grass":
        _terrain_geom(
            spec,
            "ground",
            mu,
            material=grass_mat,
            solref=list(cfg.grass_solref),
            solimp=[*cfg.grass_solimp, 0.5, 2.0],
            priority=SOFT_PRIORITY,
            **plane,
        )
        r, hgt = cfg.obstacle_radius, cfg.obstacle_height
        for i, (x, y) in enumerate(obstacle_positions(cfg)):
            _terrain_geom(
                spec,
                f"obstacle{i}",
                mu,
                contype=TERRAIN_CONTYPE | OBSTACLE_BIT,
                type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                size=[r, r, hgt],
                pos=[float(x), float(y), 0.0],
                rgba=[0.32, 0.56, 0.22, 1.0],
                solref=list(cfg.obstacle_solref),
                solimp=[*cfg.obstacle_solimp, 0.5, 2.0],
                priority=SOFT_PRIORITY,
            )
    else:  # SceneConfig already checks the kind
        raise ValueError(f"unknown scene kind {cfg.kind!r}")


def ground_height(cfg: SceneConfig, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Terrain surface height at (x, y) (arrays of one shape), ignoring grass obstacles.

    rough: bilinear interpolation of the heightfield samples (MuJoCo collides with the
    triangulated field; the two agree at the samples and differ by far less than the cell
    relief between them).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if cfg.kind in ("plane", "grass"):
        return np.zeros(np.broadcast(x, y).shape)
    if cfg.kind == "incline":
        return np.tan(math.radians(cfg.incline_deg)) * x + 0.0 * y
    if cfg.kind == "ramp":
        a = math.radians(cfg.ramp_deg)
        L, P, h = cfg.ramp_length, cfg.plateau_length, cfg.ramp_height
        x0 = cfg.ramp_start
        x1 = x0 + L * math.cos(a)
        x2 = x1 + P
        x3 = x2 + L * math.cos(a)
        z = np.interp(x, [x0, x1, x2, x3], [0.0, h, h, 0.0], left=0.0, right=0.0)
        inside = np.abs(y) <= cfg.ramp_width / 2
        return np.where(inside, z, 0.0)
    if cfg.kind == "rough":
        h = rough_heights(cfg)
        ny, nx = h.shape
        hx, hy = cfg.rough_size[0] / 2, cfg.rough_size[1] / 2
        u = (x + hx) / (2 * hx) * (nx - 1)
        v = (y + hy) / (2 * hy) * (ny - 1)
        inside = (u >= 0) & (u <= nx - 1) & (v >= 0) & (v <= ny - 1)
        u = np.clip(u, 0, nx - 1)
        v = np.clip(v, 0, ny - 1)
        i0 = np.minimum(np.floor(u).astype(np.int64), nx - 2)
        j0 = np.minimum(np.floor(v).astype(np.int64), ny - 2)
        fu, fv = u - i0, v - j0
        z = (
            h[j0, i0] * (1 - fu) * (1 - fv)
            + h[j0, i0 + 1] * fu * (1 - fv)
            + h[j0 + 1, i0] * (1 - fu) * fv
            + h[j0 + 1, i0 + 1] * fu * fv
        )
        return np.where(inside, z, 0.0)
    raise ValueError(f"unknown scene kind {cfg.kind!r}")

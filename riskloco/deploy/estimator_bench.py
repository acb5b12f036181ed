"""The base-velocity estimator (:mod:`riskloco.deploy.estimator`) against the simulator's true
velocity, in-process (no DDS): accuracy, the choices that matter, and the time per call.

:func:`simulate` steps one :class:`riskloco.sim.BatchSim` world at 200 Hz exactly as the sim
bridge does (5 ms physics steps, the bridge's sensor model :func:`riskloco.deploy.bridge.
go2_sensors`), runs a policy at 50 Hz on either the true base velocity or one estimator's
output, and feeds every 5 ms sample to a set of estimators side by side, optionally through
a sensor-noise model (:class:`SensorNoise`: the bridge's sensors are exact, a Go2's are not).

``python -m riskloco.deploy.estimator_bench [--seconds 10] [--vx 0.5] [--sweep]`` prints,
for the shipped PPO policy walking on the true velocity and on the estimator: the RMS error
of each variant (the fused filter, legs only, the accelerometer only, the foot-sphere centre
instead of the rolling contact point, no slip gate) with clean, noisy and harsh sensors, and
the microseconds per update; ``--sweep`` adds the filter's two noise settings on a grid.

Why noise: the bridge's accelerometer is the exact difference of the simulated velocity, so
on clean sensors dead reckoning alone is exact (the ``accel_only`` row) and says nothing of
a robot; the filter's settings were chosen on the noisy and harsh rows.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from riskloco.deploy.estimator import (
    EstimatorConfig,
    Go2LegKinematics,
    VelocityEstimator,
    quat_to_matrix,
)
from riskloco.domains import Real
from riskloco.limits import PolicyFile, Seconds

__all__ = ["SensorNoise", "HARSH", "simulate", "variants", "sweep", "bench_estimator", "main"]


@dataclass(frozen=True)
class SensorNoise:
    """Sensor errors added to the bridge's exact sensors (per 5 ms sample, SDK order)."""

    accel_std: float = 0.5
    """White accelerometer noise (m/s^2): a MEMS IMU's own is ~0.03; most of this is
    vibration of the trunk at each touchdown."""
    accel_bias: float = 0.1
    """Constant accelerometer bias per axis (m/s^2, random sign)."""
    gyro_std: float = 0.02
    """White gyro noise (rad/s)."""
    dq_std: float = 0.1
    """White joint-velocity noise (rad/s): the motors' dq is a differentiated encoder."""
    q_std: float = 0.002
    """White joint-position noise (rad)."""
    tilt_deg: float = 1.0
    """Constant error of the IMU's attitude (a rotation about the base's x axis, degrees)."""
    seed: int = 0


def _rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(9))
    return q


def variants() -> dict[str, EstimatorConfig]:
    """The estimator (``fused``) and the variants that show which of its parts matter."""
    base = EstimatorConfig()
    return {
        "fused": base,
        "legs_only": replace(base, accel_noise=1e4),  # gain ~1: the newest feet alone
        # no foot ever in stance, and no decay when lifted: dead reckoning
        "accel_only": replace(base, contact_force=1e9, lifted_s=1e9),
        "sphere_centre": replace(base, rolling_contact=False),
        "no_gate": replace(base, gate=1e9),
    }


def simulate(
    policy: str | Path,
    seconds: float = 10.0,
    vx: float = 0.5,
    feed: str = "true",
    estimators: dict[str, EstimatorConfig] | None = None,
    noise: SensorNoise | None = None,
    variant: str = "fast",
    scene: str = "plane",
    settle_s: float = 1.0,
) -> dict[str, Any]:
    """Walk ``policy`` at ``vx`` for ``seconds`` (50 Hz policy, 200 Hz physics and sensors)
    with the base velocity in its observation from ``feed`` (``"true"`` or the name of one of
    ``estimators``). Returns, per estimator, the RMS error against the true base velocity
    (``rms_xy``: sqrt of the mean of the squared x and y errors; ``rms_z``, per-axis
    ``rms``) over the samples after ``settle_s``, and the mean time per update (us); the
    walk's tracking metrics (:func:`riskloco.deploy.loopback.tracking_metrics` on the true
    velocity at the 50 Hz ticks) and whether it fell."""
    import torch

    from riskloco.deploy.bridge import go2_sensors
    from riskloco.deploy.loopback import tracking_metrics
    from riskloco.deploy.robot import MODEL_FROM_SDK, PolicyController, RobotState
    from riskloco.deploy.runner import load_deploy_policy, projected_gravity

    torch.set_num_threads(1)
    estimators = dict(variants() if estimators is None else estimators)
    if feed != "true" and feed not in estimators:
        raise ValueError(f"feed must be 'true' or one of {list(estimators)}, got {feed!r}")
    lp = load_deploy_policy(policy)
    dt = 0.005
    sim = _standing_sim(variant, scene, dt, lp.kp, lp.kd)
    frame = sim.frame()
    kin = Go2LegKinematics()
    ests = {k: VelocityEstimator(c, kin) for k, c in estimators.items()}
    spent = dict.fromkeys(ests, 0.0)
    ctrl = PolicyController(lp.policy, lp.action_scale, lp.clip_actions)
    cmd = np.array([vx, 0.0, 0.0])
    rng = np.random.default_rng(noise.seed) if noise else None
    bias = rng.choice([-1.0, 1.0], 3) * noise.accel_bias if noise else np.zeros(3)
    tilt = _rot_x(noise.tilt_deg) if noise else np.eye(3)
    steps = int(round(seconds / dt))
    prev_vw = np.zeros(3)
    true_v, est_v = [], {k: [] for k in ests}
    tick_v, fell = [], []
    target = None
    for k in range(steps):
        s = go2_sensors(frame, prev_vw, dt)
        prev_vw = s["v_w"]
        q, dq, quat, gyro, acc = _sensed(s, noise, rng, bias, tilt)
        t = k * dt
        for name, e in ests.items():
            t0 = time.perf_counter()
            e.update(t, q, dq, quat, gyro, acc, s["foot_force"])
            spent[name] += time.perf_counter() - t0
            est_v[name].append(e.velocity_b())
        true_v.append(s["v_b"])
        if k % 4 == 0:  # the 50 Hz policy on this sample
            v_obs = s["v_b"] if feed == "true" else ests[feed].velocity_b()
            rs = RobotState(v_obs, gyro, projected_gravity(quat), q, dq)
            target = ctrl(rs, cmd)
            tick_v.append(s["v_b"])
            tl = math.acos(max(-1.0, min(1.0, -float(frame.projected_gravity_b[0, 2]))))
            h = float(frame.base_pos_w[0, 2]) - float(sim.ground_height(frame.base_pos_w[:, :2])[0])
            fell.append(bool(frame.base_contact[0]) or tl > 1.0 or h < 0.12)
        frame = sim.step(torch.as_tensor(target[MODEL_FROM_SDK], dtype=torch.float32)[None])
    sim.close()
    true_v = np.array(true_v)
    sel = np.arange(len(true_v)) * dt >= settle_s
    out: dict[str, Any] = {
        "feed": feed,
        "noise": asdict(noise) if noise else None,
        "walk": tracking_metrics(np.array(tick_v), cmd, np.array(fell)),
        "estimators": {},
    }
    for name in ests:
        err = np.array(est_v[name])[sel] - true_v[sel]
        out["estimators"][name] = _errors(err, spent[name] / steps, ests[name].gated)
    return out


def _standing_sim(variant: str, scene: str, dt: float, kp: float, kd: float) -> Any:
    """One Go2 world (physics step ``dt``, one step per control step) standing in its spawn
    pose on ``scene``, with the policy's PD gains."""
    import torch

    from riskloco.robots.go2 import INIT_BASE_HEIGHT
    from riskloco.sim import BatchSim, SceneConfig, SimConfig

    sim = BatchSim(
        SimConfig(variant=variant, scene=SceneConfig(kind=scene), dt=dt, decimation=1, nthread=1),
        num_worlds=1,
        seed=0,
    )
    qpos = sim.default_qpos.clone()[None]
    qpos[0, 2] = INIT_BASE_HEIGHT if scene == "plane" else float(sim.spawn_height(qpos[:, :2])[0])
    sim.reset_worlds(torch.tensor([0]), qpos.float(), torch.zeros(1, 18))
    sim.set_pd_gains(torch.full((1, 12), kp), torch.full((1, 12), kd))
    return sim


def _sensed(
    s: dict[str, Any],
    noise: SensorNoise | None,
    rng: np.random.Generator | None,
    bias: np.ndarray,
    tilt: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """``(q, dq, quat, gyro, accel)`` of a :func:`riskloco.deploy.bridge.go2_sensors`
    sample, with ``noise`` (drawn from ``rng`` in that order; none without it)."""
    q, dq, quat, gyro, acc = s["q"], s["dq"], s["quat"], s["gyro"], s["accel"]
    if noise is not None:
        q = q + rng.normal(0, noise.q_std, 12)
        dq = dq + rng.normal(0, noise.dq_std, 12)
        gyro = gyro + rng.normal(0, noise.gyro_std, 3)
        acc = acc + bias + rng.normal(0, noise.accel_std, 3)
        quat = _mat_to_quat(quat_to_matrix(quat) @ tilt)
    return q, dq, quat, gyro, acc


def _errors(err: np.ndarray, s_per_update: float, gated: int) -> dict[str, Any]:
    """One estimator's errors ``err[T, 3]`` against the true velocity: RMS in xy, z and per
    axis, the mean; its time per update (us) and its gated feet."""
    return {
        "rms_xy": float(np.sqrt(np.mean(err[:, :2] ** 2))),
        "rms_z": float(np.sqrt(np.mean(err[:, 2] ** 2))),
        "rms": np.sqrt(np.mean(err**2, axis=0)).tolist(),
        "mean_err": err.mean(axis=0).tolist(),
        "us_per_update": s_per_update * 1e6,
        "gated_feet": gated,
    }


HARSH = SensorNoise(accel_std=2.0, accel_bias=0.3, dq_std=0.3, tilt_deg=3.0, seed=1)
"""Four times the accelerometer noise, three times the bias, dq and tilt errors."""


def sweep(
    policy: str, seconds: float = 10.0, vx: float = 0.5
) -> dict[str, dict[str, dict[str, float]]]:
    """RMS error (x, y) of the filter over a grid of ``accel_noise`` x ``leg_noise`` (gate
    as the default), the policy on the true velocity, with :class:`SensorNoise` and
    :data:`HARSH` sensors: how much the two noise settings matter."""
    base = EstimatorConfig()
    grid = {
        f"accel_noise {a:g}, leg_noise {g:g}": replace(base, accel_noise=a, leg_noise=g)
        for a in (0.1, 0.3, 0.5, 1.0, 3.0)
        for g in (0.1, 0.2, 0.4)
    }
    out: dict[str, dict[str, dict[str, float]]] = {}
    for label, noise in (("noisy", SensorNoise()), ("harsh", HARSH)):
        r = simulate(policy, seconds, vx, feed="true", estimators=grid, noise=noise)
        out[label] = {k: {"rms_xy": e["rms_xy"], "bias_x": e["mean_err"][0]} for k, e in
                      r["estimators"].items()}  # fmt: skip
    print("sweep (policy on the true velocity): RMS x, y (m/s) with noisy / harsh sensors")
    for k in grid:
        n, h = out["noisy"][k], out["harsh"][k]
        print(f"  {k:32s} {n['rms_xy']:.3f} / {h['rms_xy']:.3f}  (x bias {h['bias_x']:+.3f})")
    return out


def bench_estimator(
    seconds: Seconds = 10.0,
    vx: Annotated[float, Real(-1.0, 1.0)] = 0.5,
    policy: PolicyFile = None,
    with_sweep: bool = False,
) -> dict:
    """The figures of docs/deploy.md's estimator section: every variant's RMS error with the
    policy on the true velocity and on the fused estimate, clean and with
    :class:`SensorNoise`, and the time per update.

    Args:
        seconds: walking time per run (s).
        vx: forward command (m/s).
        policy: policy file (default: the shipped PPO).
        with_sweep: also run :func:`sweep`.
    """
    if policy is None:
        from riskloco.policies import shipped_family

        policy = next(p for p in shipped_family() if Path(p).name == "ppo.pt")
    rows = {}
    for feed in ("true", "fused"):
        for label, noise in (("clean", None), ("noisy", SensorNoise()), ("harsh", HARSH)):
            r = simulate(policy, seconds, vx, feed=feed, noise=noise)
            rows[f"{feed}/{label}"] = r
            w = r["walk"]
            print(
                f"policy on {feed:5s} velocity, {label} sensors: tracking error "
                f"{w['tracking_error']:.3f} m/s, vx mean {w['vx_mean']:.3f}, fell {w['fell']}"
            )
            for name, e in r["estimators"].items():
                print(
                    f"  {name:13s} RMS xy {e['rms_xy']:.3f} m/s, z {e['rms_z']:.3f}, mean "
                    f"error ({', '.join(f'{x:+.3f}' for x in e['mean_err'])}), "
                    f"{e['us_per_update']:.1f} us/update, {e['gated_feet']} feet gated"
                )
    if with_sweep:
        rows["sweep"] = sweep(policy, seconds, vx)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="walking time per run (s)")
    ap.add_argument("--vx", type=float, default=0.5, help="forward command (m/s)")
    ap.add_argument("--policy", default=None, help="policy file (default: the shipped PPO)")
    ap.add_argument("--json", default=None, help="also write every figure to this file")
    ap.add_argument("--sweep", action="store_true", help="also sweep accel_noise x leg_noise")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        print(f"--seconds must be > 0, got {a.seconds}", file=sys.stderr)
        return 2
    rows = bench_estimator(a.seconds, a.vx, a.policy, a.sweep)
    if a.json:
        from riskloco.io import atomic_write_json

        atomic_write_json(a.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

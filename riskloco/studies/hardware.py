"""The paper's hardware study rebuilt as sim-to-sim scenes (its table "Policy performance
across three environments").

Scenes and tasks, each a scripted command sequence with a heading controller:

``flat``   walk forward ``course_m`` metres and back (backwards) on flat ground; success =
           course completed without a fall within ``time_limit_s``; time = completion time
``ramp``   traverse an unseen ramp (up, plateau, down) at a constant 0.7 m/s; success = past
           the ramp's end without a fall within ``time_limit_s``; time = completion time
``grass``  80 s on soft ground with hidden 11 cm obstacles, forward and back every 10 s at
           0.5 m/s; success = still on its feet after 80 s; time = time-to-live

Each policy runs ``trials`` worlds at once (each with its own randomised gains and initial
state). Reward/sec is the task reward collected per second alive. Either contact variant can
be chosen, so fast-contact policies can be judged on accurate contacts (sim-to-sim).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402

from riskloco.envs.config import VelocityEnvConfig  # noqa: E402
from riskloco.envs.mdp.observations import obs_slices  # noqa: E402
from riskloco.studies.common import (  # noqa: E402
    atomic_write_csv,
    atomic_write_text,
    family_order,
    markdown_table,
)
from riskloco.studies.evaluate import policy_label, policy_seed  # noqa: E402


@dataclass(frozen=True)
class HardwareTask:
    scene: str
    speed: float
    time_limit_s: float
    course_m: float = 0.0  # flat: out-and-back distance; ramp: x to pass
    swap_s: float = 0.0  # grass: reverse direction every swap_s


TASKS: dict[str, HardwareTask] = {
    "flat": HardwareTask("flat", speed=0.5, time_limit_s=40.0, course_m=3.0),
    "ramp": HardwareTask("ramp", speed=0.7, time_limit_s=30.0),
    "grass": HardwareTask("grass", speed=0.5, time_limit_s=80.0, swap_s=10.0),
}


def task_env_config(task: HardwareTask, trials: int, variant: str, seed: int) -> VelocityEnvConfig:
    base = VelocityEnvConfig()
    return replace(
        base,
        num_envs=trials,
        seed=seed,
        scenario=task.scene,
        episode_length_s=task.time_limit_s + 10.0,
        sim=replace(base.sim, variant=variant),
        commands=replace(base.commands, curriculum=False, resample_s=1e9, standing_fraction=0.0),
        randomization=replace(base.randomization, yaw_range=(0.0, 0.0), xy_range=0.0),
    )


def _yaw(quat: torch.Tensor) -> torch.Tensor:
    w, x, y, z = quat.unbind(1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@torch.no_grad()
def run_task(policy, task: HardwareTask, trials: int = 15, variant: str = "fast", seed: int = 0):
    """Run one policy on one scene; one row per trial."""
    from riskloco.envs.velocity import VelocityEnv

    env = VelocityEnv(task_env_config(task, trials, variant, seed))
    obs, _, _ = env.reset()
    n = env.num_envs
    dt = env.control_dt
    cmd_sl = obs_slices()["velocity_command"]
    goal_x = task.course_m if task.scene == "flat" else float(_ramp_end(env))
    phase = torch.zeros(n, dtype=torch.long)  # flat: 0 out, 1 back
    alive = torch.ones(n, dtype=torch.bool)
    done = torch.zeros(n, dtype=torch.bool)
    t_end = torch.full((n,), float("nan"))
    reward = torch.zeros(n, dtype=torch.float64)
    start_x = env.frame.base_pos_w[:, 0].clone()
    steps = int(math.ceil(task.time_limit_s / dt))
    for k in range(steps):
        t = k * dt
        f = env.frame
        x = f.base_pos_w[:, 0] - start_x
        yaw = _yaw(f.base_quat_w)
        direction = torch.ones(n)
        if task.scene == "flat":
            phase = torch.where((phase == 0) & (x >= goal_x), torch.ones_like(phase), phase)
            direction = torch.where(phase == 0, 1.0, -1.0)
        elif task.swap_s > 0:
            direction = torch.full((n,), 1.0 if int(t // task.swap_s) % 2 == 0 else -1.0)
        cmd = torch.zeros(n, 3)
        cmd[:, 0] = direction * task.speed
        cmd[:, 1] = torch.clamp(-1.0 * f.base_pos_w[:, 1], -0.3, 0.3)
        cmd[:, 2] = torch.clamp(-1.5 * yaw, -1.0, 1.0)
        env.commands_mgr.commands[:] = cmd
        obs[:, cmd_sl] = cmd
        act = policy(obs)
        obs, _, rew, term, _, _ = env.step(act)
        live = alive & ~done
        reward += torch.where(live, rew.double(), torch.zeros_like(rew.double()))
        fell = live & term
        alive &= ~fell
        t_end = torch.where(fell, torch.full_like(t_end, t + dt), t_end)
        if task.scene == "flat":
            finished = live & ~fell & (phase == 1) & (x <= 0.0)
        elif task.scene == "ramp":
            finished = live & ~fell & (x >= goal_x)
        else:
            finished = torch.zeros(n, dtype=torch.bool)
        t_end = torch.where(finished, torch.full_like(t_end, t + dt), t_end)
        done |= finished
        if not bool((alive & ~done).any()):
            break
    horizon = task.time_limit_s
    success = alive & (done if task.scene in ("flat", "ramp") else torch.ones(n, dtype=torch.bool))
    t_end = torch.where(torch.isnan(t_end), torch.full_like(t_end, horizon), t_end)
    return pd.DataFrame(
        {
            "trial": np.arange(n),
            "scene": task.scene,
            "success": success.numpy(),
            "fell": (~alive).numpy(),
            "time_s": t_end.numpy(),
            "reward_per_s": (reward / t_end.double()).numpy(),
        }
    )


def _ramp_end(env) -> float:
    """x (m) past the ramp's far foot, plus half a body length: where the course ends."""
    sc = env.cfg.sim.scene
    run = sc.ramp_length * math.cos(math.radians(sc.ramp_deg))
    return sc.ramp_start + 2 * run + sc.plateau_length + 0.3


def run_hardware(
    checkpoints: Sequence[str],
    out_dir: str | Path,
    scenes: Sequence[str] = ("flat", "ramp", "grass"),
    trials: int = 15,
    variant: str = "fast",
    seed: int = 0,
) -> dict[str, Path]:
    from riskloco.rl.checkpoint import load_policy

    out = Path(out_dir)
    frames = []
    for ckpt in checkpoints:
        pol = load_policy(ckpt)
        for s in scenes:
            if s not in TASKS:
                raise ValueError(f"unknown hardware scene {s!r}; valid: {', '.join(TASKS)}")
            df = run_task(pol, TASKS[s], trials=trials, variant=variant, seed=seed)
            df.insert(0, "seed", policy_seed(pol))
            df.insert(0, "policy", policy_label(pol))
            frames.append(df)
            print(
                f"  {policy_label(pol):>12s} | {s:>5s}: success {df['success'].mean():.0%}, "
                f"time {df['time_s'].mean():.1f}s, reward/s {df['reward_per_s'].mean():.3f}",
                flush=True,
            )
    trials_df = pd.concat(frames, ignore_index=True)
    table = hardware_table(trials_df)
    paths = {
        "trials": atomic_write_csv(trials_df, out / f"hardware_trials_{variant}.csv"),
        "table": atomic_write_csv(table, out / f"hardware_table_{variant}.csv"),
    }
    paths["report"] = atomic_write_text(out / f"hardware_{variant}.md", hardware_markdown(table, trials, variant))
    return paths


def hardware_table(trials_df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (scene, pol), g in trials_df.groupby(["scene", "policy"], sort=False):
        rows.append(
            {
                "scene": scene,
                "policy": pol,
                "trials": len(g),
                "time_s": g["time_s"].mean(),
                "time_s_std": g["time_s"].std(ddof=0),
                "success_pct": 100.0 * g["success"].mean(),
                "reward_per_s": g["reward_per_s"].mean(),
                "reward_per_s_std": g["reward_per_s"].std(ddof=0),
            }
        )
    df = pd.DataFrame(rows)
    order = {p: i for i, p in enumerate(family_order(df["policy"]))}
    df["_o"] = df["policy"].map(order)
    return df.sort_values(["scene", "_o"], key=lambda c: c if c.name == "_o" else c.map({"flat": 0, "ramp": 1, "grass": 2})).drop(columns="_o").reset_index(drop=True)


PAPER_TABLE = pd.DataFrame(
    [
        ("flat", "alpha=0.05", "18.0 ± 5.0", 100, "1.05 ± 0.20"),
        ("flat", "alpha=0.25", "15.0 ± 7.0", 100, "1.31 ± 0.25"),
        ("flat", "PPO", "12.0 ± 6.0", 100, "1.35 ± 0.30"),
        ("ramp", "alpha=0.05", "19.0 ± 8.0", 55, "0.95 ± 0.35"),
        ("ramp", "alpha=0.25", "12.5 ± 6.4", 70, "1.32 ± 0.32"),
        ("ramp", "PPO", "7.4 ± 6.3", 30, "1.18 ± 0.46"),
        ("grass", "alpha=0.05", "77.0 ± 9.4", 85, "1.01 ± 0.13"),
        ("grass", "alpha=0.25", "59.2 ± 28.1", 60, "1.14 ± 0.32"),
        ("grass", "PPO", "64.2 ± 36.0", 55, "1.09 ± 0.44"),
    ],
    columns=["scene", "policy", "paper time/TTL (s)", "paper succ (%)", "paper reward/s"],
)


def hardware_markdown(table: pd.DataFrame, trials: int, variant: str) -> str:
    t = table.copy()
    t["time/TTL (s)"] = [f"{a:.1f} ± {b:.1f}" for a, b in zip(t["time_s"], t["time_s_std"])]
    t["succ (%)"] = t["success_pct"].round(0).astype(int)
    t["reward/s"] = [f"{a:.2f} ± {b:.2f}" for a, b in zip(t["reward_per_s"], t["reward_per_s_std"])]
    t = t[["scene", "policy", "trials", "time/TTL (s)", "succ (%)", "reward/s"]]
    merged = t.merge(PAPER_TABLE, on=["scene", "policy"], how="left").fillna("")
    lines = [
        f"# Hardware-like study (sim-to-sim, contact variant `{variant}`)",
        "",
        f"{trials} trials per policy per scene, mean ± std. Time is the completion time for",
        "flat and ramp and the time-to-live for grass (capped at the time limit). The paper's",
        "numbers, measured on a real Go2, stand beside this project's simulated ones.",
        "",
        markdown_table(merged),
        "",
    ]
    return "\n".join(lines)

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.domains import check_count, comma_list
from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.io import check_output_dir, output_lock
from riskloco.paper import PAPER_TABLE
from riskloco.rl.checkpoint import feed_rewards, reset_rewards
from riskloco.studies.core.common import (
    STORE_DIR,
    atomic_write_csv,
    atomic_write_text,
    family_order,
    markdown_table,
    store_key,
)
from riskloco.studies.core.configs import HardwareStudy
from riskloco.studies.core.evaluate import checked_family, ended_returns, policy_label, policy_seed
from riskloco.studies.core.policies import policy_env_config

__all__ = [
    "HardwareTask",
    "TASKS",
    "TRIAL_COLUMNS",
    "TABLE_COLUMNS",
    "task_env_config",
    "run_task",
    "run",
    "run_hardware",
    "scaled_tasks",
    "hardware_table",
    "hardware_markdown",
]

SCENE_KINDS = ("flat", "ramp", "grass")

#: columns of :func:`run_task`'s frame (``run_hardware`` adds ``policy`` and ``seed`` first)
TRIAL_COLUMNS = (
    "trial",
    "scene",
    "success",
    "fell",
    "time_s",
    "completion_s",
    "ttl_s",
    "reward_per_s",
    "distance_m",
    "spawn_fall",
    "walk_fall",
)
#: a fall within this many seconds of the trial's start is a spawn fall (50 control steps)
SPAWN_S = 1.0
#: columns of :func:`hardware_table`
TABLE_COLUMNS = (
    "scene",
    "policy",
    "trials",
    "successes",
    "time_s",
    "time_s_std",
    "time_n",
    "ttl_s",
    "ttl_s_std",
    "success_pct",
    "reward_per_s",
    "reward_per_s_std",
    "distance_m",
    "spawn_fall_pct",
    "walk_fall_pct",
)


@dataclass(frozen=True)
class HardwareTask:
    """One scene's task. ``scene`` is both the scenario (``riskloco scenarios``) and the task
    logic: ``flat`` (out ``course_m`` and back), ``ramp`` (past the ramp's end) or ``grass``
    (survive, reversing direction every ``swap_s`` seconds; 0 never reverses)."""

    scene: str
    speed: float
    time_limit_s: float
    course_m: float = 0.0  # flat: out-and-back distance
    swap_s: float = 0.0  # grass: reverse direction every swap_s
    min_track_fraction: float = 0.5  # grass: share of the commanded path that must be walked

    def __post_init__(self) -> None:
        if self.scene not in SCENE_KINDS:
            raise ValueError(
                f"unknown hardware scene {self.scene!r}; valid: {', '.join(SCENE_KINDS)}"
            )
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s}")
        if self.scene == "flat" and not self.course_m > 0:
            raise ValueError(f"the flat task needs course_m > 0, got {self.course_m}")
        if self.swap_s < 0:
            raise ValueError(f"swap_s must be >= 0, got {self.swap_s}")


TASKS: dict[str, HardwareTask] = {
    "flat": HardwareTask("flat", speed=0.5, time_limit_s=40.0, course_m=3.0),
    "ramp": HardwareTask("ramp", speed=0.7, time_limit_s=30.0),
    "grass": HardwareTask("grass", speed=0.5, time_limit_s=80.0, swap_s=10.0),
}


def task_env_config(
    task: HardwareTask,
    trials: int,
    variant: str,
    seed: int,
    robot_task: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The env of one task: ``trials`` worlds in ``task.scene``, facing +x at the origin,
    training randomisation of gains and joint state, no time-out inside the task; the robot
    of ``robot_task`` (the policy's, :func:`policy_env_config`; None: the Go2)."""
    cfg = evaluation_config(
        trials,
        base=robot_task,
        seed=seed,
        variant=variant,
        scenario=task.scene,
        episode_length_s=task.time_limit_s + 10.0,
        scripted_commands=True,
    )
    return replace(cfg, commands=replace(cfg.commands, standing_fraction=0.0))


def _yaw(quat: torch.Tensor) -> torch.Tensor:
    w, x, y, z = quat.unbind(1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _commands(task: HardwareTask, frame, phase: torch.Tensor, t: float) -> torch.Tensor:
    """The scripted command [n, 3]: the task's forward speed (signed by the direction) and a
    heading controller holding y = 0 and yaw = 0."""
    n = phase.shape[0]
    if task.scene == "flat":
        direction = torch.where(phase == 0, 1.0, -1.0)
    elif task.swap_s > 0:
        direction = torch.full((n,), 1.0 if int(t // task.swap_s) % 2 == 0 else -1.0)
    else:
        direction = torch.ones(n)
    cmd = torch.zeros(n, 3)
    cmd[:, 0] = direction * task.speed
    cmd[:, 1] = torch.clamp(-1.0 * frame.base_pos_w[:, 1], -0.3, 0.3)
    cmd[:, 2] = torch.clamp(-1.5 * _yaw(frame.base_quat_w), -1.0, 1.0)
    return cmd


@torch.no_grad()
def run_task(
    policy, task: HardwareTask, trials: int = 15, variant: str = "fast", seed: int = 0
) -> pd.DataFrame:
    """Run one policy on one scene, ``trials`` worlds at once; one row per trial with
    :data:`TRIAL_COLUMNS`.

    ``success``: flat and ramp, the course completed without a fall within the time limit;
    grass, on its feet at the time limit while tracking (the paper's "remained on its feet
    while tracking commands"): the path walked is at least ``min_track_fraction`` of the
    commanded one, so standing still does not count. ``time_s``: when the trial ended (at
    completion, at a fall, or at the time limit). ``completion_s``: the completion time of a
    successful flat or ramp trial (NaN otherwise: a fall or a time-out completes nothing).
    ``ttl_s``: the time-to-live, when it fell, else the time limit, or the completion time
    for a completed course (it was still standing then). ``reward_per_s``: the env's
    episode return until the trial ended (read from ``info["episode"]`` at a fall, from the
    env's running episode return at completion or the limit), per second. ``distance_m``:
    the path walked along x until then (sum of |dx|), which tells a trial that survived by
    standing still from one that walked.

    Trial ``i`` is the same world (initial state, gains, terrain) for every policy run with
    the same ``seed``, so policies can be compared trial by trial.
    """
    from riskloco.envs.velocity import VelocityEnv

    check_count("trials", trials)
    env = VelocityEnv(task_env_config(task, trials, variant, seed, policy_env_config(policy)))
    obs, _, _ = env.reset()
    reset_rewards(policy)
    st = _Trials.start(env, task)
    steps = max(1, int(math.floor(task.time_limit_s / env.control_dt + 1e-9)))
    for k in range(steps):
        cmd = _commands(task, st.frame, st.phase, k * env.control_dt)
        env.set_commands(cmd, obs)
        obs, _, rew, term, trunc, info = env.step(policy(obs))
        feed_rewards(policy, rew, term | trunc)
        st.update(env, task, (k + 1) * env.control_dt, term, trunc, info)
        if not bool((st.alive & ~st.done).any()):
            break
    running = st.alive & ~st.done  # reached the time limit on its feet
    st.reward = torch.where(running, env.episode_return.double(), st.reward)
    env.close()
    return _trial_frame(st, task, steps * env.control_dt)


@dataclass
class _Trials:
    """The state of :func:`run_task`'s trials, ``[n]`` each: the flat course's phase (0 out,
    1 back), on its feet, course completed, when it ended, its reward, the path walked."""

    frame: Any
    ramp_end: float
    phase: torch.Tensor
    alive: torch.Tensor
    done: torch.Tensor
    t_end: torch.Tensor
    reward: torch.Tensor
    start_x: torch.Tensor
    prev_x: torch.Tensor
    distance: torch.Tensor

    @classmethod
    def start(cls, env, task: HardwareTask) -> _Trials:
        n, frame = env.num_envs, env.frame
        start_x = frame.base_pos_w[:, 0].clone()
        return cls(
            frame=frame,
            ramp_end=_ramp_end(env) if task.scene == "ramp" else float("nan"),
            phase=torch.zeros(n, dtype=torch.long),
            alive=torch.ones(n, dtype=torch.bool),
            done=torch.zeros(n, dtype=torch.bool),
            t_end=torch.full((n,), float("nan"), dtype=torch.float64),
            reward=torch.full((n,), float("nan"), dtype=torch.float64),
            start_x=start_x,
            prev_x=start_x.clone(),
            distance=torch.zeros(n, dtype=torch.float64),
        )

    def update(self, env, task: HardwareTask, t_now: float, term, trunc, info) -> None:
        """After one control step: falls, the path walked, completed courses."""
        live = self.alive & ~self.done
        fell = live & term
        if bool(fell.any()):
            self.reward = torch.where(fell, ended_returns(info, term | trunc), self.reward)
        self.alive &= ~fell
        self.t_end = torch.where(fell, t_now, self.t_end)
        # worlds that fell were reset inside step: their frame is a new episode's, ignored
        self.frame = env.frame
        going = live & ~fell
        x = self.frame.base_pos_w[:, 0]
        self.distance += torch.where(going, (x - self.prev_x).abs().double(), 0.0)
        self.prev_x = x.clone()
        if task.scene == "flat":
            rel = x - self.start_x
            self.phase = torch.where(
                going & (self.phase == 0) & (rel >= task.course_m), 1, self.phase
            )
            finished = going & (self.phase == 1) & (rel <= 0.0)
        elif task.scene == "ramp":
            finished = going & (x >= self.ramp_end)
        else:
            finished = torch.zeros_like(going)
        if bool(finished.any()):
            self.reward = torch.where(finished, env.episode_return.double(), self.reward)
        self.t_end = torch.where(finished, t_now, self.t_end)
        self.done |= finished


def _trial_frame(st: _Trials, task: HardwareTask, horizon: float) -> pd.DataFrame:
    """:func:`run_task`'s rows from the trials' final state."""
    if task.scene in ("flat", "ramp"):
        success = st.alive & st.done
    else:  # on its feet *while tracking*: it must have walked half the commanded path
        need = task.min_track_fraction * task.speed * horizon
        success = st.alive & (st.distance >= need)
    t_end = torch.where(torch.isnan(st.t_end), horizon, st.t_end)
    completion = torch.where(success & st.done, t_end, float("nan"))
    return pd.DataFrame(
        {
            "trial": np.arange(len(t_end)),
            "scene": task.scene,
            "success": success.numpy(),
            "fell": (~st.alive).numpy(),
            "time_s": t_end.numpy(),
            "completion_s": completion.numpy(),
            "ttl_s": t_end.numpy(),
            "reward_per_s": (st.reward / t_end).numpy(),
            "distance_m": st.distance.numpy(),
            "spawn_fall": (~st.alive & (t_end <= SPAWN_S)).numpy(),
            "walk_fall": (~st.alive & (t_end > SPAWN_S)).numpy(),
        }
    ).loc[:, list(TRIAL_COLUMNS)]


def _ramp_end(env) -> float:
    """x (m) past the ramp's far foot, plus half a body length: where the course ends."""
    sc = env.cfg.sim.scene
    run = sc.ramp_length * math.cos(math.radians(sc.ramp_deg))
    return sc.ramp_start + 2 * run + sc.plateau_length + 0.3


def _resolve_tasks(
    scenes: Sequence[str | HardwareTask], tasks: Mapping[str, HardwareTask] | None
) -> list[HardwareTask]:
    table = {**TASKS, **(tasks or {})}
    out = []
    for s in scenes:
        if isinstance(s, HardwareTask):
            out.append(s)
        elif s in table:
            out.append(table[s])
        else:
            raise ValueError(f"unknown hardware scene {s!r}; valid: {', '.join(table)}")
    if not out:
        raise ValueError("need at least one scene")
    return out


def run(cfg: HardwareStudy) -> dict[str, Path]:
    """The hardware study as sim-to-sim scenes: flat ground, a ramp, grass with hidden cones."""
    check_output_dir(cfg.out)
    ckpts = checked_family(cfg.checkpoints)
    tasks = scaled_tasks(cfg.time_limit_scale) if cfg.time_limit_scale != 1.0 else None
    with output_lock(cfg.out, label="riskloco study hardware"):
        return run_hardware(
            ckpts, cfg.out, comma_list(cfg.scenes), cfg.trials, cfg.variant, tasks=tasks
        )


def scaled_tasks(scale: float) -> dict[str, HardwareTask]:
    """:data:`TASKS` with every time limit times ``scale``."""
    return {k: replace(v, time_limit_s=v.time_limit_s * scale) for k, v in TASKS.items()}


def run_hardware(
    checkpoints: Sequence[Any],
    out_dir: str | Path,
    scenes: Sequence[str | HardwareTask] = ("flat", "ramp", "grass"),
    trials: int = 15,
    variant: str = "fast",
    seed: int = 0,
    tasks: Mapping[str, HardwareTask] | None = None,
    progress: bool = True,
) -> dict[str, Path]:
    """Run every checkpoint on every scene and write, under ``out_dir``,
    ``hardware_trials_<variant>.csv`` (one row per trial), ``hardware_table_<variant>.csv``
    (the paper's table: one row per scene and policy) and ``hardware_<variant>.md``.

    ``scenes``: names of :data:`TASKS` (or of ``tasks``, which override or add entries) or
    :class:`HardwareTask` objects. ``checkpoints``: files or policy objects. Returns the
    paths by kind: ``trials``, ``table``, ``report``.
    """
    from riskloco.progress import Progress
    from riskloco.studies.core.common import check_out_dir
    from riskloco.studies.core.evaluate import load_policies

    check_count("trials", trials)
    todo = _resolve_tasks(scenes, tasks)
    out = check_out_dir(out_dir)
    loaded = load_policies(checkpoints)  # every checkpoint checked before any simulation
    # work unit: simulated trial-seconds (an upper bound: a trial may end early)
    work = {id(t): trials * t.time_limit_s for t in todo}
    bar = Progress(len(loaded) * sum(work.values()), "hardware", enabled=progress)
    store = out / STORE_DIR
    frames = []
    for (pol, _src), item in zip(loaded, checkpoints, strict=True):
        label, pseed = policy_label(pol), policy_seed(pol)
        key = store_key(item, ["hardware", todo, trials, variant, seed])
        kept = store / f"{key}_{variant}.csv" if key else None
        if kept is not None and kept.is_file():  # this checkpoint, these settings: done before
            frames.append(pd.read_csv(kept))
            bar.skip(sum(work.values()), f"{label} seed {pseed}: reused ({kept.name})")
            continue
        mine = []
        for task in todo:
            df = run_task(pol, task, trials=trials, variant=variant, seed=seed)
            df.insert(0, "seed", pseed)
            df.insert(0, "policy", label)
            mine.append(df)
            ok = df["success"].astype(bool)
            comp = df.loc[ok, "completion_s"]
            bar.advance(work[id(task)])
            bar.finished(
                f"{label:>12s} | {task.scene:>5s}: success {ok.mean():.0%}, "
                + (
                    f"completion {comp.mean():.1f}s over {ok.sum()} successes, "
                    if task.scene != "grass" and ok.any()
                    else ""
                )
                + f"TTL {df['ttl_s'].mean():.1f}s, reward/s {df['reward_per_s'].mean():.3f}"
            )
        frames.extend(mine)
        if kept is not None:
            atomic_write_csv(pd.concat(mine, ignore_index=True), kept)
    trials_df = pd.concat(frames, ignore_index=True)
    table = hardware_table(trials_df)
    comparisons = hardware_comparisons(trials_df, limits=scene_limits(todo))
    paths = {
        "trials": atomic_write_csv(trials_df, out / f"hardware_trials_{variant}.csv"),
        "table": atomic_write_csv(table, out / f"hardware_table_{variant}.csv"),
    }
    paths["report"] = atomic_write_text(
        out / f"hardware_{variant}.md",
        hardware_markdown(table, trials, variant, todo, comparisons),
    )
    return paths


def with_spawn_split(trials_df: pd.DataFrame) -> pd.DataFrame:
    """``trials_df`` with ``spawn_fall`` / ``walk_fall`` (a fall within :data:`SPAWN_S` of the
    trial's start, or later), derived from ``fell`` and ``ttl_s`` where absent (trial tables
    written before the split)."""
    if {"spawn_fall", "walk_fall"} <= set(trials_df.columns) or "fell" not in trials_df:
        return trials_df
    fell = trials_df["fell"].astype(bool)
    early = trials_df["ttl_s"].astype(float) <= SPAWN_S
    return trials_df.assign(spawn_fall=fell & early, walk_fall=fell & ~early)


def _fall_split(g: pd.DataFrame) -> dict[str, float]:
    if "spawn_fall" not in g:
        return {"spawn_fall_pct": float("nan"), "walk_fall_pct": float("nan")}
    past = int((~g["spawn_fall"].astype(bool)).sum())  # trials that lived past the spawn
    walk = 100.0 * float(g["walk_fall"].astype(float).sum()) / past if past else float("nan")
    return {"spawn_fall_pct": 100.0 * float(g["spawn_fall"].astype(float).mean()),
            "walk_fall_pct": walk}  # fmt: skip


def hardware_table(trials_df: pd.DataFrame) -> pd.DataFrame:
    """Per (scene, policy): trials and successes; ``time_s`` / ``time_s_std`` (ddof 0) the
    paper's "Time/TTL" column: the completion time over the *successful* trials for flat and
    ramp (NaN with no success; ``time_n`` says how many trials it averages), the
    time-to-live over all trials for grass; ``ttl_s`` / ``ttl_s_std`` the time-to-live over
    all trials in every scene; success %, mean and std of reward/s, mean distance; the falls
    split by the time since the spawn: ``spawn_fall_pct`` (% of trials that fell within
    :data:`SPAWN_S`), ``walk_fall_pct`` (% of the trials that lived past it that fell later;
    NaN when none did). Rows in scene order flat, ramp, grass, then by family order."""
    trials_df = with_spawn_split(trials_df)
    rows = []
    for (scene, pol), g in trials_df.groupby(["scene", "policy"], sort=False):
        ok = g["success"].astype(bool)
        if scene == "grass":
            t = g["ttl_s"]
        else:
            t = g.loc[ok, "completion_s"]
        rows.append(
            {
                "scene": scene,
                "policy": pol,
                "trials": len(g),
                "successes": int(ok.sum()),
                "time_s": float(t.mean()) if len(t) else float("nan"),
                "time_s_std": float(t.std(ddof=0)) if len(t) else float("nan"),
                "time_n": int(len(t)),
                "ttl_s": float(g["ttl_s"].mean()),
                "ttl_s_std": float(g["ttl_s"].std(ddof=0)),
                "success_pct": 100.0 * float(ok.astype(float).mean()),
                "reward_per_s": float(g["reward_per_s"].mean()),
                "reward_per_s_std": float(g["reward_per_s"].std(ddof=0)),
                "distance_m": float(g["distance_m"].mean()),
                **_fall_split(g),
            }
        )
    df = pd.DataFrame(rows, columns=list(TABLE_COLUMNS))
    scenes = list(dict.fromkeys(df["scene"]))
    scene_rank = {
        s: (SCENE_KINDS.index(s) if s in SCENE_KINDS else len(SCENE_KINDS) + i)
        for i, s in enumerate(scenes)
    }
    pol_rank = {p: i for i, p in enumerate(family_order(df["policy"]))}
    key = df["scene"].map(scene_rank) * (len(pol_rank) + 1) + df["policy"].map(pol_rank)
    return df.iloc[np.argsort(key.to_numpy(), kind="stable")].reset_index(drop=True)


#: per-trial quantities compared between policies, paired by trial
PAIRED_QUANTITIES = {
    "success": "success",
    "ttl_s": "time-to-live (s)",
    "reward_per_s": "reward/s",
    "spawn_fall": "falls in the first 1 s",
    "walk_fall": "falls after 1 s",
}
#: the paired quantities where lower is better
FALL_QUANTITIES = ("spawn_fall", "walk_fall")


def quantity_bounds(col: str, limit_s: float | None) -> dict[str, tuple[float, float]]:
    """The range a per-trial quantity's mean can take, for :func:`replicate`'s ``bounds``:
    a success share lies in [0, 1], a time-to-live in [0, the scene's time limit]."""
    if col in ("success", "spawn_fall", "walk_fall"):
        return {"mean": (0.0, 1.0)}
    if col in ("ttl_s", "completion_s", "time_s") and limit_s is not None and limit_s > 0:
        return {"mean": (0.0, float(limit_s))}
    return {}


def scene_limits(tasks: Sequence[HardwareTask] | Mapping[str, HardwareTask]) -> dict[str, float]:
    """``{scene: time limit (s)}`` of the tasks run."""
    items = tasks.values() if isinstance(tasks, Mapping) else tasks
    return {t.scene: float(t.time_limit_s) for t in items}


def hardware_comparisons(
    trials_df: pd.DataFrame,
    baseline: str = "PPO",
    n_boot: int = 2000,
    seed: int = 0,
    limits: Mapping[str, float] | None = None,
) -> pd.DataFrame:
    """Each policy minus ``baseline`` per scene on success (a share), time-to-live and
    reward/s, paired by trial (trial ``i`` is the same world for every policy: trials are
    resampled jointly) with the seed term where a policy has several seeds (see
    :mod:`riskloco.studies.core.stats`). Completion times are not compared pairwise: they exist
    only for each policy's own successes. Intervals lie within what the quantity can take
    (a share difference within [-1, 1]; a time-to-live difference within +- the scene's
    time limit from ``limits``, ``{scene: seconds}``).

    Columns seed, scene, policy, quantity, difference, lo, hi, verdict. ``seed == "all"``:
    the pooled comparison; where a policy and the baseline share two or more training
    seeds, each seed's own paired difference follows (seed ``s`` of the policy against seed
    ``s`` of the baseline on the same trials): with two seeds the pooled interval's seed
    term has one degree of freedom, and these rows are what show whether the seeds agree in
    direction. Empty without the baseline."""
    from riskloco.studies.core.stats import replicate, seed_comparisons, verdict

    cols = ["seed", "scene", "policy", "quantity", "difference", "lo", "hi", "verdict"]
    if baseline not in set(trials_df["policy"]):
        return pd.DataFrame(columns=cols)
    trials_df = with_spawn_split(trials_df)

    def row(label, scene, col: str, c) -> dict:
        better = "lower" if col in FALL_QUANTITIES else "higher"
        return {"seed": label, "scene": scene, "policy": c.a, "quantity": PAIRED_QUANTITIES[col],
                "difference": c.estimate, "lo": c.lo, "hi": c.hi,
                "verdict": verdict(c, better)}  # fmt: skip

    rows, per_seed = [], []
    for scene, g in trials_df.groupby("scene", sort=False):
        lim = (limits or {}).get(str(scene))
        for col in (c for c in PAIRED_QUANTITIES if c in g.columns):
            ep = g.assign(
                **{"return": g[col].astype(float), "terminated": False, "world": g["trial"]}
            ).drop(columns="scene")
            bounds = quantity_bounds(col, lim)
            reps = replicate(ep, ["mean"], n_boot=n_boot, seed=seed, bounds=bounds)
            for p in reps.policies:
                if p == baseline:
                    continue
                rows.append(row("all", scene, col, reps.compare("mean", p, baseline)))
                for k, cs in seed_comparisons(
                    ep, ["mean"], p, baseline, n_boot=n_boot, seed=seed, bounds=bounds
                ):
                    per_seed.append(row(k, scene, col, cs[0]))
    return pd.DataFrame(rows + per_seed, columns=cols)


def _wide(comparisons: pd.DataFrame, index: list[str]) -> pd.DataFrame:
    """Comparison rows as one table row per ``index``, one column per quantity."""
    from riskloco.studies.core.stats import fmt_ci

    cells = [
        f"{fmt_ci(d, lo, hi, '.2f')} {v}"
        for d, lo, hi, v in zip(
            comparisons["difference"], comparisons["lo"], comparisons["hi"], comparisons["verdict"]
        )
    ]
    wide = comparisons.assign(cell=cells).pivot_table(
        index=index, columns="quantity", values="cell", aggfunc="first", sort=False
    )
    wide = wide.reindex(columns=list(PAIRED_QUANTITIES.values())).reset_index()
    wide.columns.name = None
    return wide.rename(columns={"success": "success share"})


def hardware_markdown(
    table: pd.DataFrame,
    trials: int,
    variant: str,
    tasks: Sequence[HardwareTask] | None = None,
    comparisons: pd.DataFrame | None = None,
) -> str:
    """The report: this project's table beside the paper's numbers (where the scene and
    policy label match), and the paired comparisons against PPO."""

    t = table.copy()

    def time_cell(row) -> str:
        if row["time_n"] == 0 or not np.isfinite(row["time_s"]):
            return "n/a (no success)"
        n = "" if row["scene"] == "grass" else f" (n={int(row['time_n'])})"
        return f"{row['time_s']:.1f} ± {row['time_s_std']:.1f}{n}"

    t["time/TTL (s)"] = [time_cell(r) for _, r in t.iterrows()]
    t["TTL (s)"] = [f"{a:.1f} ± {b:.1f}" for a, b in zip(t["ttl_s"], t["ttl_s_std"])]
    t["succ (%)"] = [f"{v:.0f}" for v in t["success_pct"]]
    t["reward/s"] = [f"{a:.2f} ± {b:.2f}" for a, b in zip(t["reward_per_s"], t["reward_per_s_std"])]
    t["dist (m)"] = [f"{v:.1f}" for v in t["distance_m"]]
    t["falls <= 1 s (%)"] = ["n/a" if np.isnan(v) else f"{v:.0f}" for v in t["spawn_fall_pct"]]
    t["falls > 1 s (%)"] = ["n/a" if np.isnan(v) else f"{v:.0f}" for v in t["walk_fall_pct"]]
    t = t[
        ["scene", "policy", "trials", "time/TTL (s)", "TTL (s)", "succ (%)", "reward/s",
         "dist (m)", "falls <= 1 s (%)", "falls > 1 s (%)"]
    ]  # fmt: skip
    merged = t.merge(PAPER_TABLE, on=["scene", "policy"], how="left")
    for c in PAPER_TABLE.columns[2:]:
        merged[c] = merged[c].fillna("")
    lines = [
        f"# Hardware-like study (sim-to-sim, contact variant `{variant}`)",
        "",
        f"{trials} trials per policy per scene, mean ± std. Time/TTL is, as in the paper, the",
        "completion time for flat and ramp, averaged over the *successful* trials only (n",
        "of them; a fall or a time-out completes nothing), and the time-to-live for grass.",
        "TTL is the time-to-live of every trial (until its fall, else the time limit or the",
        "completed course). Dist is the mean path walked along x (a grass success with a",
        "short distance stood still). Falls are split by the time since the spawn: within",
        "1 s of the trial's start (% of trials), and later (% of the trials that lived past",
        "1 s). The paper's numbers, measured on a real Go2, stand beside this project's",
        "simulated ones.",
        "",
    ]
    lines += _tasks_section(tasks)
    lines += [markdown_table(merged), ""]
    lines += _hardware_comparisons_section(comparisons)
    return "\n".join(lines)


def _tasks_section(tasks: Sequence[HardwareTask] | None) -> list[str]:
    """One line per task: speed, time limit, course."""
    lines: list[str] = []
    if tasks:
        lines += ["Tasks:", ""]
        for task in tasks:
            extra = {"flat": f", course {task.course_m:g} m out and back", "grass": ""}.get(
                task.scene, ""
            )
            if task.scene == "grass" and task.swap_s > 0:
                extra = f", direction reversed every {task.swap_s:g} s"
            lines.append(
                f"- `{task.scene}`: {task.speed:g} m/s, time limit {task.time_limit_s:g} s{extra}"
            )
        lines.append("")
    return lines


def _hardware_comparisons_section(comparisons: pd.DataFrame | None) -> list[str]:
    """The paired differences against PPO, pooled and per training seed."""
    lines: list[str] = []
    if comparisons is not None and not comparisons.empty:
        pooled = comparisons["seed"].astype(str) == "all"
        lines += [
            "## Paired differences against PPO",
            "",
            "Each policy minus PPO, trial by trial (trial i is the same world for every",
            "policy; trials resampled jointly), 95% bootstrap intervals; `tie` when the",
            "interval contains 0. Intervals lie within what the quantity can take (a share",
            "difference in [-1, 1], a time-to-live difference within +- the time limit).",
            "",
            markdown_table(_wide(comparisons[pooled], ["scene", "policy"])),
            "",
        ]
        if (~pooled).any():
            lines += [
                "### Each training seed",
                "",
                "Seed s of each policy minus seed s of PPO on the same trials (two trainings",
                "each; the pooled intervals above carry the seed-to-seed spread, these show",
                "whether the seeds agree in direction).",
                "",
                markdown_table(_wide(comparisons[~pooled], ["scene", "policy", "seed"])),
                "",
            ]
    return lines

"""The commands of ``riskloco`` (registered in :data:`riskloco.cli.COMMANDS`).

Each command checks its inputs (flags, files, checkpoints against the env it runs, output
paths) before any simulation, then calls one library function. Every flag's help line comes
from the ``Args:`` section of the command's docstring or from the config field's docstring.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import tyro

if TYPE_CHECKING:
    from riskloco.studies.registry import Study

from riskloco.domains import (
    SEED,
    Each,
    Int,
    Maybe,
    OneOf,
    Real,
    check_tree_paths,
    check_value,
    comma_list,
    command,
    deferred,
)
from riskloco.envs.scenarios import SCENARIOS, check_scenario, describe
from riskloco.io import (
    check_not_input,
    check_output_dir,
    check_output_file,
    output_lock,
)
from riskloco.paths import Checkpoint, CsvFile, OutputDir, OutputFile
from riskloco.rl.checkpoint import check_resumable, load_checkpoint
from riskloco.rl.config import (
    MAX_NUM_ENVS,
    MAX_TOTAL_STEPS,
    GymEnvConfig,
    RunnerConfig,
    TrainConfig,
    config_from_dict,
    structural_changes,
)
from riskloco.rl.risk import ALPHA
from riskloco.rl.runs import check_run_folder

__all__ = [
    "train",
    "run_train",
    "evaluate",
    "select",
    "study",
    "sweep",
    "reproduce",
    "demo",
    "export",
    "play",
    "replay",
    "scenarios",
    "tasks",
    "bench",
    "resume_defaults",
    "task_argv",
]

Variant = Literal["fast", "accurate"]
#: the domains of the commands' own flags (a config's fields declare theirs)
Seed = Annotated[int, SEED]
Alphas = Annotated[tuple[float, ...], Each(ALPHA)]
#: the path flags (riskloco.paths): checked on the file system before any work
Checkpoints = Annotated[tyro.conf.Positional[list[str]], Each(Checkpoint())]
OutDir = Annotated[str, OutputDir()]
#: a logged episode return (replay's CSV): a Go2 episode's is below 1e4 in size; a value
#: beyond 1e9 is no return, and sums of such values overflow to inf in the tables
RETURN = Real(-1e9, 1e9)


# -- train ------------------------------------------------------------------------------------


def _flag_value(args: Sequence[str], names: Sequence[str]) -> str | None:
    """The value of the last ``--name VALUE`` / ``--name=VALUE`` among ``args``."""
    val = None
    for i, a in enumerate(args):
        for n in names:
            if a == n and i + 1 < len(args):
                val = args[i + 1]
            elif a.startswith(n + "="):
                val = a[len(n) + 1 :]
    return val


def resume_defaults(ckpt_path: str) -> TrainConfig:
    """The config a ``--resume`` run starts from: the checkpoint's own, writing into the
    checkpoint's run folder (``.../RUN/checkpoints/x.pt`` -> ``RUN``; a checkpoint elsewhere
    starts a new run folder under ``runs/``). Flags the user gives override it."""
    ckpt = load_checkpoint(ckpt_path)
    saved = config_from_dict(ckpt["config"])
    p = Path(ckpt_path).absolute()
    if p.parent.name == "checkpoints":
        runner = replace(
            saved.runner, log_dir=str(p.parent.parent.parent), run_name=p.parent.parent.name
        )
    else:
        runner = replace(saved.runner, log_dir=RunnerConfig().log_dir, run_name=None)
    return replace(saved, runner=replace(runner, resume=str(ckpt_path)))


TRAIN_HELP = """Train a policy: `riskloco train --algo cvar-ppo --alpha 0.25 --seed 0`.

The task is a subcommand, named by its id or its short name (`riskloco tasks` lists them):
env:go2 = riskloco/Go2Velocity-v0 (the default, the Go2 on MuJoCo: `--env.scenario push`,
`--env.sim.variant accurate`), env:go1 = riskloco/Go1Velocity-v0, env:tiny, env:risk-choice,
env:gym (`--env.id Pendulum-v1`), e.g. `riskloco train riskloco/Tiny-v0 --env.num-envs 16
--steps 20000`. `--resume CKPT` continues a
run as it was configured (its config comes from the checkpoint); flags given beside it
override, except seed, algorithm, env and network, which a resume keeps. A numbered
checkpoint older than its run's newest is refused in its own run folder (history is never
rewritten); with `--runner.run-name NEW` it branches into a new run folder that records its
parent."""


def task_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` with a task id (``riskloco/Go1Velocity-v0``) in place of its subcommand
    (``env:go1``): ``riskloco train`` takes either."""
    from riskloco.envs.tasks import tasks as registered

    names = {t.id: f"env:{t.name}" for t in registered() if t.config_class is not None}
    out = list(argv)
    for i, a in enumerate(out):
        if a in names and (i == 0 or out[i - 1] != "--env.id"):  # not env:gym's --env.id value
            out[i] = names[a]
    return out


def train(argv: list[str], prog: str = "riskloco train") -> None:
    """Train a policy (PPO, CVaR-PPO, CPPO, capped PPO, DPPO) on a task (the Go2 by default,
    `riskloco tasks` lists them); `--resume CKPT` continues a run as it was configured."""
    argv = task_argv(argv)
    resume = _flag_value(argv, ("--resume", "--runner.resume"))
    # name the flag as the user typed it (the last one given wins, as for its value)
    typed = [a.split("=")[0] for a in argv if a.split("=")[0] in ("--resume", "--runner.resume")]
    flag = typed[-1] if typed else "--resume"
    default = saved = ckpt = None
    if resume not in (None, "None"):
        check_value(flag, Checkpoint(), resume)  # '' would read the folder '.'
        Checkpoint().check_path(flag, resume)
        ckpt = load_checkpoint(resume)
        check_resumable(ckpt, resume)
        default = resume_defaults(resume)
        saved = config_from_dict(ckpt["config"])
    with deferred():  # the fields' domains are checked by run_train, each named by its flag
        cfg = tyro.cli(
            TrainConfig,
            args=argv,
            default=default,
            prog=prog,
            description=TRAIN_HELP,
            config=(tyro.conf.CascadeSubcommandArgs,),
        )
    cfg.validate()
    if saved is not None and ckpt is not None:
        bad = structural_changes(saved, cfg)
        if bad:
            raise ValueError(
                f"cannot resume {resume} with these settings: {'; '.join(bad)}. A resumed run "
                "keeps its seed, algorithm, env and network; drop these flags, or start a new "
                "run without --resume"
            )
        if int(ckpt["iteration"]) >= cfg.num_iterations:
            raise ValueError(
                f"{resume} is at iteration {ckpt['iteration']} ({ckpt['env_steps']:,} env "
                f"steps), the end of a {cfg.total_steps:,}-step run: nothing to continue; "
                "give a larger --steps to train on"
            )
    print(f"run folder: {run_train(cfg)}")


train.takes_argv = True  # type: ignore[attr-defined]


def run_train(cfg: TrainConfig) -> Path:
    """Check ``cfg`` (every field, the gymnasium env's spaces, the run folder's place and
    history) and train; returns the run folder."""
    cfg.validate()
    if isinstance(cfg.env, GymEnvConfig):
        cfg.env.check_spaces()
    check_tree_paths(cfg)
    run = Path(cfg.runner.log_dir) / (cfg.runner.run_name or "run")
    check_output_dir(run, "--runner.log-dir")
    check_output_dir(run / "checkpoints", "--runner.log-dir")  # a resume writes there
    if cfg.runner.run_name is not None or cfg.runner.resume is not None:
        # a new run never takes a folder that holds a run's records; a resume continues only
        # from its run's newest checkpoint (or branches into a new folder): rl.runs
        check_run_folder(cfg)
    from riskloco.rl.runner import train as train_runner  # after the checks: torch-heavy

    return Path(train_runner(cfg))


# -- evaluation, selection, studies -----------------------------------------------------------


def evaluate(
    checkpoints: Checkpoints,
    scenarios: str = "all",
    protocol: Literal["paper", "local", "smoke", "demo", "long"] = "local",
    variant: Variant = "fast",
    cvar_alpha: Alphas = (0.1, 0.25),
    out: OutDir = "results/eval",
    seed: Seed = 0,
) -> None:
    """Evaluate checkpoints in scenarios: mean return and CVaR of return per (policy,
    scenario) with intervals over seeds, and a tidy CSV of episode returns.

    Args:
        checkpoints: checkpoint files (.pt) written by `riskloco train` (Go2 policies).
        scenarios: 'all' (nominal + the paper's eight), 'paper', 'hardware', or a comma list.
        protocol: 'paper' = 1000 worlds x 6000 steps, reset every 100; 'local' = 128 x 1000;
            'long' = 256 worlds, one episode each of up to 20 s (one spawn per world).
        variant: contact model to evaluate on (sim-to-sim: train fast, judge accurate).
        cvar_alpha: CVaR levels to report, each in (0, 1].
        out: output folder (episodes.csv, summary.csv, summary.md, per-policy parts).
        seed: seed of the evaluation worlds (the same for every policy).
    """
    from riskloco.studies.core.evaluate import run_evaluate

    # checks every input, then holds --out's lock while it writes (a second evaluate into the
    # same folder is refused)
    run_evaluate(checkpoints, scenarios, protocol, variant, cvar_alpha, out, seed)


def select(
    checkpoints: Checkpoints,
    scenario: str = "nominal",
    bandit: str = "eb-ucb",
    block_steps: Annotated[int, Int(1, 10**6)] = 10,
    total_steps: Annotated[int, Int(1, 10**9)] = 5000,
    worlds: Annotated[int, Int(1, MAX_NUM_ENVS)] = 7,
    variant: Variant = "fast",
    confidence: Annotated[float, Real(0.0, 1.0, lo_open=True, hi_open=True)] = 0.05,
    reward_range: str = "auto",
    calibration_steps: Annotated[int, Int(1, 10**9)] = 1000,
    out: OutDir = "results/select",
    seed: Seed = 0,
) -> None:
    """Online policy selection (Algorithm 2): each world runs its own bandit over the given
    policies, switching every `block_steps` control steps; prints which policy it converges
    to and when.

    Args:
        checkpoints: the policies to choose among (Go2 checkpoints).
        scenario: where to run: a scenario (`riskloco scenarios`) or a bandit scene (flat, ramp,
            grass).
        bandit: selection rule: eb-ucb, ucb1, thompson, sw-eb-ucb, cvar-ucb.
        block_steps: control steps per decision (the paper's T).
        total_steps: control steps per world.
        worlds: independent worlds, each with its own bandit.
        variant: contact model.
        confidence: the bandit's confidence delta in (0, 1) (not used by thompson).
        reward_range: the range R of block returns the bandit assumes: 'auto' (q95 - q05 of
            the block returns of every arm run alone on a calibration run in other worlds),
            'online' (the bandit's running max - min), or a number.
        calibration_steps: control steps each arm runs alone for reward_range 'auto'.
        out: output folder for select_<scenario>.csv.
        seed: seed of the worlds and the bandits.
    """
    from riskloco.studies.bandit_study import run_select

    r_spec = _range(reward_range)
    check_output_dir(out)
    with output_lock(out, label="riskloco select"):  # removed again if nothing was written
        run_select(
            checkpoints,
            scenario,
            bandit,
            block_steps,
            total_steps,
            worlds,
            variant,
            confidence,
            r_spec,
            calibration_steps,
            out,
            seed,
        )


def _range(text: str) -> float | str:
    """``--reward-range``: 'auto', 'online' or a positive number."""
    if text in ("auto", "online"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise ValueError(
            f"--reward-range must be 'auto', 'online' or a number > 0, got {text!r}"
        ) from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--reward-range must be 'auto', 'online' or a number > 0, got {text!r}")
    return v


def study(argv: list[str], prog: str) -> None:
    """Run one of the paper's studies and write its data, figures and Markdown report:
    `riskloco study {training,robustness,hardware,bandit,...} [FLAGS]`."""
    from riskloco.studies.registry import STUDIES

    table = {name: functools.partial(_study_command, entry) for name, entry in STUDIES.items()}
    _group(argv, prog, table, "study", plural="studies")


study.takes_argv = True  # type: ignore[attr-defined]


# -- sweeps, reproduction, demo ---------------------------------------------------------------


def _sweep_tasks() -> tuple[str, ...]:
    """What ``sweep --env`` takes: every task with an env config, by short name and by id."""
    from riskloco.envs.tasks import tasks as registered

    have = [t for t in registered() if t.env_cfg is not None or t.robot is not None]
    return tuple(t.name for t in have) + tuple(t.id for t in have)


def _sweep_task(env: str) -> Any:
    from riskloco.envs.tasks import tasks as registered

    return next(t for t in registered() if env in (t.name, t.id))


def sweep(
    algos: str = "ppo,cvar-ppo",
    alphas: Alphas = (0.05, 0.1, 0.25, 0.5, 0.75),
    seeds: Annotated[int, Int(1, 10_000)] = 3,
    steps: Annotated[int, Int(1, MAX_TOTAL_STEPS)] = 5_000_000,
    num_envs: Annotated[int, Int(1, MAX_NUM_ENVS)] = 1024,
    root: OutDir = "runs/sweep",
    backend: Literal["local", "ray"] = "local",
    address: str | None = None,
    cpus_per_trial: Annotated[float, Real(0.0, 1024.0, lo_open=True)] = 2.0,
    max_retries: Annotated[int, Int(0, 100)] = 2,
    share_warmup: bool = True,
    env: Annotated[str, OneOf(_sweep_tasks())] = "go2",
) -> None:
    """Train a grid (algorithms x alphas x seeds) on a task (the Go2 by default): one trial after another here, or
    as Ray tasks (`--backend ray`, a cluster with `--address`). Finished trials (same config,
    configured steps reached) are skipped; failed ones are retried, then reported while the
    others go on; progress lines give an ETA.

    Args:
        algos: comma-separated algorithms (ppo gets one trial per seed whatever the alphas).
        alphas: CVaR levels, each in (0, 1].
        seeds: seeds per (algorithm, alpha): 0 .. seeds-1.
        steps: env steps per trial.
        num_envs: parallel worlds per trial.
        root: sweep folder (one run folder per trial, sweep.json).
        backend: 'local' (this process) or 'ray' (Ray tasks; needs the ray extra).
        address: Ray cluster address, e.g. 'auto' or 'ray://head:10001' (implies --backend ray).
        cpus_per_trial: CPUs Ray reserves per trial.
        max_retries: retries of a failing trial.
        share_warmup: train each seed's PPO trial first and start its CVaR-PPO trials from
            PPO's checkpoint at the end of lambda's warm-up (150 iterations on the Go2), which
            is what those trials' first 150 updates are (docs/risk.md); saves about 3.7M env
            steps per CVaR-PPO trial at 1024 envs.
        env: the task, by its short name or id (`riskloco tasks`): 'go2' (the Go2 on
            MuJoCo), 'go1', or a synthetic env such as 'tiny' (one torch thread per trial: a
            cluster or a resume checked in seconds, bit for bit).
    """
    from riskloco.sweep import make_grid, run_sweep

    check_output_dir(root, "--root")
    task = _sweep_task(env)
    env_cfg: Any = task.config_class(num_envs=num_envs)
    if task.robot is None:  # a synthetic env: one thread per trial
        runner = RunnerConfig(log_dir=root, num_threads=1, update_threads=1)
    else:
        runner = RunnerConfig(log_dir=root)
    base = TrainConfig(env=env_cfg, total_steps=steps, runner=runner)
    base.validate()
    trials = make_grid(comma_list(algos), alphas, range(seeds))
    if address is not None or backend == "ray":
        _require_ray()
    status = run_sweep(
        base,
        trials,
        root,
        backend=backend,
        address=address,
        cpus_per_trial=cpus_per_trial,
        max_retries=max_retries,
        share_warmup=share_warmup,
    )
    failed = [k for k, v in status.items() if v["status"] == "failed"]
    print(f"{len(status) - len(failed)}/{len(status)} trials done; status in {root}/sweep.json")
    if failed:
        raise RuntimeError(f"{len(failed)} trial(s) failed: {', '.join(failed)}")


def reproduce(
    scale: Literal["smoke", "local", "paper"] = "smoke",
    out: Annotated[str | None, Maybe(OutputDir())] = None,
    family: str | None = None,
    address: str | None = None,
    workers: Annotated[int, Int(1, 1024)] = 1,
    only: str | None = None,
) -> None:
    """Reproduce the paper end to end and write one report (training comparison, robustness,
    hardware-like and bandit studies, the dose-response study, the paper's numbers beside
    this project's), with progress lines and an ETA.

    Args:
        scale: 'smoke' (minutes, tiny budgets), 'local' (this machine, hours), 'paper'
            (the paper's scale: 10 seeds, 2048 envs, ~61M steps per policy; for a cluster).
        out: output folder (default results/reproduce_<scale>).
        family: 'shipped' or a folder of checkpoints to use as the family instead of training it.
        address: Ray cluster address for the training runs (e.g. 'auto').
        workers: parallel training runs on this machine (Ray) when > 1.
        only: run this one step alone: family, training, robustness, hardware_fast,
            hardware_accurate, bandit, risk or report (the steps that use the family need
            it trained, or --family).
    """
    from riskloco.studies.pipeline.reproduce import run_reproduce

    if address is not None or workers > 1:
        _require_ray()
    folder = out or f"results/reproduce_{scale}"
    check_output_dir(folder)
    with output_lock(folder, label="riskloco reproduce"):
        run_reproduce(scale, folder, family=family, address=address, workers=workers, only=only)


def demo(
    out: OutDir = "demo_output",
    checkpoints: Annotated[tuple[str, ...], Each(Checkpoint(), min_len=0)] = (),
    no_video: bool = False,
) -> None:
    """The whole system in a few minutes: the shipped family evaluated in nine scenarios,
    online selection in two scenes, a clip and a report (what `make demo` runs).

    Args:
        out: output folder (REPORT.md and the studies' files).
        checkpoints: Go2 checkpoints to use instead of the shipped family.
        no_video: skip the clip.
    """
    from riskloco.studies.core.evaluate import load_policies
    from riskloco.studies.pipeline.demo import run_demo

    check_output_dir(out)
    if checkpoints:
        load_policies(list(checkpoints))
    with output_lock(out, label="riskloco demo"):
        run_demo(out, list(checkpoints) or None, video=not no_video)


# -- single checkpoints: export, play; logged data: replay; lists ------------------------------


def export(
    checkpoint: Annotated[tyro.conf.Positional[str], Checkpoint()],
    out: Annotated[str | None, Maybe(OutputFile(suffixes=(".onnx",)))] = None,
) -> None:
    """Export a checkpoint's policy (normaliser included) to ONNX and check it against
    onnxruntime on random inputs.

    Args:
        checkpoint: a checkpoint file (.pt) written by `riskloco train` (any env); an
            alpha-conditioned one (alpha-dppo) exports with alpha as a second input.
        out: the .onnx file to write (default: the checkpoint's path with .onnx).
    """
    from riskloco.rl.checkpoint import split_alpha_spec
    from riskloco.rl.export import export_onnx

    path, _ = split_alpha_spec(checkpoint)  # export_onnx refuses an @ALPHA, naming why
    load_checkpoint(path)
    target = out or str(Path(path).with_suffix(".onnx"))
    check_output_file(target, "--out", suffixes=(".onnx",))
    check_not_input(target, [checkpoint])
    with output_lock(target, folder=False, label="riskloco export"):
        print(f"wrote {export_onnx(checkpoint, target)}")


def play(
    checkpoint: Annotated[tyro.conf.Positional[str | None], Maybe(Checkpoint())] = None,
    scenario: str = "nominal",
    variant: Variant = "fast",
    seconds: Annotated[float, Real(0.0, 120.0, lo_open=True)] = 6.0,
    vx: Annotated[float, Real(-1.0, 1.0)] = 0.5,
    out: Annotated[str, OutputFile(suffixes=(".mp4", ".gif"))] = "results/play.mp4",
) -> None:
    """Render a short video of the robot under a checkpoint (or under zero action).

    Args:
        checkpoint: a Go2 checkpoint (.pt); none renders the zero action.
        scenario: scenario to play in (`riskloco scenarios`).
        variant: contact model.
        seconds: clip length, in (0, 120].
        vx: forward speed command (m/s), in [-1, 1].
        out: the video file, .mp4 or .gif.
    """
    from riskloco.play import play as run_play
    from riskloco.sim.render import check_backend
    from riskloco.studies.core.evaluate import load_policies

    check_scenario(scenario, "--scenario")
    check_output_file(out, "--out", suffixes=(".mp4", ".gif"))
    if checkpoint is not None:
        check_not_input(out, [checkpoint])
        load_policies([checkpoint])
    check_backend()
    with output_lock(out, folder=False, label="riskloco play"):
        path = run_play(
            checkpoint, scenario=scenario, variant=variant, seconds=seconds, vx=vx, out=out
        )
    print(f"wrote {path}")


def replay(
    csv: Annotated[tyro.conf.Positional[str], CsvFile()],
    scenario: str | None = None,
    bandits: str = "eb-ucb,ucb1,thompson,sw-eb-ucb,cvar-ucb",
    trials: Annotated[int, Int(1, 10**6)] = 200,
    blocks: Annotated[int, Int(1, 10**7)] = 500,
    out: Annotated[str | None, Maybe(OutputFile(suffixes=(".csv",)))] = None,
    seed: Seed = 0,
) -> None:
    """Offline mode: replay bandits on logged returns (e.g. the robustness study's episode
    CSV, filtered to one scenario) and compare their regret without re-simulating.

    Args:
        csv: a CSV with columns 'policy' and 'return' (and 'scenario' to filter on).
        scenario: keep only this scenario's rows.
        bandits: comma-separated bandits to compare.
        trials: independent replays per bandit.
        blocks: pulls per replay (the horizon H).
        out: write the comparison table to this CSV.
        seed: seed of the replays.
    """
    from riskloco.bandit import NAMES
    from riskloco.io import atomic_write_csv, read_table
    from riskloco.studies.core.common import markdown_table

    names = comma_list(bandits)
    for name in names:
        if name not in NAMES:
            raise ValueError(f"--bandits: unknown bandit {name!r}; valid: {', '.join(NAMES)}")
    if out:
        check_output_file(out, "--out", suffixes=(".csv",))
        check_not_input(out, [csv])
    df = read_table(csv, "CSV", columns=("policy",), numeric={"return": RETURN}, text=("policy",))
    if scenario is not None:
        if "scenario" not in df.columns:
            raise ValueError(f"{csv} has no 'scenario' column to filter on")
        if scenario not in set(df["scenario"]):
            found = ", ".join(sorted(set(map(str, df["scenario"]))))
            raise ValueError(f"scenario {scenario!r} not in {csv}; found: {found}")
        df = df[df["scenario"] == scenario]
    with contextlib.ExitStack() as stack:
        if out:  # one writer of --out from here on (a second replay into it is refused)
            stack.enter_context(output_lock(out, folder=False, label="riskloco replay"))
        table = _replay_table(df, names, trials, blocks, seed)
        print(f"offline replay on {len(df)} logged returns, {trials} trials x {blocks} pulls")
        print(markdown_table(table))
        if out:
            atomic_write_csv(table, out)
            print(f"wrote {out}")


def _replay_table(df, names: list[str], trials: int, blocks: int, seed: int):
    """One row per bandit: its regret and share on the best arm after ``blocks`` pulls."""
    import pandas as pd

    from riskloco.bandit.offline import replay as run_replay

    rows = []
    for name in names:
        res = run_replay(df, name, n_trials=trials, n_blocks=blocks, seed=seed)
        last = res.history[res.history["block"] == blocks - 1]
        best = res.arm_means.idxmax()
        rows.append(
            {
                "bandit": name,
                "best arm": best,
                "share on best at H": float((last["policy"] == best).mean()),
                "regret at H": float(last["regret"].mean()),
                "regret std": float(last["regret"].std(ddof=1)),
                "pseudo-regret at H": float(last["pseudo_regret"].mean()),
            }
        )
    return pd.DataFrame(rows)


def scenarios(
    effect: Annotated[str | None, Maybe(Checkpoint())] = None,
    effect_scenarios: str = "all",
    num_envs: Annotated[int, Int(1, MAX_NUM_ENVS)] = 64,
    num_steps: Annotated[int, Int(1, 10**7)] = 500,
    variant: Variant = "fast",
    seed: Seed = 0,
) -> None:
    """List the named scenarios (use with --env.scenario, --scenario, --scenarios); with
    `--effect POLICY`, measure what each one does to that policy against nominal.

    Args:
        effect: a Go2 checkpoint: print, per scenario, the change in mean return and in fall
            rate against nominal with paired 95% intervals ('(tie)' where both include 0).
        effect_scenarios: scenarios to measure: 'all' (the paper's eight), 'paper',
            'mismatch', 'hardware' or a comma list.
        num_envs: worlds per scenario (the same seed in every scenario: paired worlds).
        num_steps: control steps per world (episodes of 100 steps).
        variant: contact model.
        seed: seed of the worlds.
    """
    if effect is None:
        for name in SCENARIOS:
            print(f"{name:>9s}  {describe(name)}")
        return
    from riskloco.studies.core.effect import run_effect

    run_effect(effect, effect_scenarios, num_envs, num_steps, 100, variant, seed)


def tasks() -> None:
    """List the registered tasks (`riskloco train TASK`): id, subcommand, robot, evaluation
    worlds and training distributions."""
    from riskloco.envs.tasks import tasks as registered

    for t in registered():
        if t.config_class is None:
            continue
        worlds = ", ".join(t.world_names()) or "none"
        print(f"{t.id}  (env:{t.name}, robot {t.robot or 'none'})")
        print(f"    {t.doc}")
        print(f"    evaluation worlds: {worlds}")
        print(f"    training distributions: {', '.join(t.train_dists)}")


def bench(argv: list[str], prog: str) -> None:
    """Benchmarks that print measured figures: `riskloco bench {env,sim,update,bandit,walk,
    contacts,deploy} [FLAGS]` (env throughput beside raw physics, the PPO update cost, bandit
    regret and decision cost, time to walk, fast against accurate contacts, deploy latency)."""
    from riskloco.bench import BENCHMARKS

    _group(
        argv, prog, {n: functools.partial(_target, t) for n, t in BENCHMARKS.items()}, "benchmark"
    )


bench.takes_argv = True  # type: ignore[attr-defined]


# -- helpers ----------------------------------------------------------------------------------


def _group(
    argv: list[str],
    prog: str,
    table: dict[str, Callable[[], Callable[..., Any]]],
    what: str,
    plural: str | None = None,
) -> None:
    """Dispatch ``argv[0]`` to the command ``table`` gives for it (a function returning the
    function tyro parses, so only the module of the one that runs is imported)."""
    if not argv or argv[0] in ("-h", "--help"):
        lines = [
            f"usage: {prog} NAME [FLAGS]   ({prog} NAME --help for its flags)",
            "",
            f"{plural or what + 's'}:",
        ]
        for name, load in table.items():
            try:
                doc = (load().__doc__ or "").strip()
                text = " ".join(doc.split("\n\n")[0].split())
            except ImportError as e:
                text = f"(unavailable here: {e})"
            lines.append(f"  {name:<11s} {text}")
        print("\n".join(lines))
        if not argv:
            raise SystemExit(2)
        return
    name = argv[0]
    if name not in table:
        raise ValueError(f"unknown {what} {name!r}; valid: {', '.join(table)}")
    with deferred():  # the domains are checked on the parsed flags, each named by its flag
        tyro.cli(command(table[name]()), args=argv[1:], prog=f"{prog} {name}")


def _target(target: str) -> Callable[..., Any]:
    """The function registered as ``"module:function"``."""
    import importlib

    mod, fn = target.split(":")
    return getattr(importlib.import_module(mod), fn)


def _study_command(study: Study) -> Callable[..., None]:
    """The command of one study: its config's fields are the flags (no prefix); it prints
    the paths the study's ``run(cfg)`` wrote."""
    run = study.load()

    def study_command(cfg) -> None:
        _print_paths(run(cfg))

    study_command.__doc__ = run.__doc__
    study_command.__annotations__ = {
        "cfg": Annotated[study.config, tyro.conf.arg(name="")],
        "return": None,
    }
    return study_command


def _print_paths(paths: dict) -> None:
    for k, p in paths.items():
        print(f"{k}: {p}")


def _require_ray() -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ValueError(
            "Ray is not installed: pip install 'riskloco[ray]', or use --backend local"
        ) from None

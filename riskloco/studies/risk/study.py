"""``riskloco study risk``: the dose-response study end to end (:func:`run`,
:func:`run_risk_study`): train what is missing, evaluate every final policy on the same
worlds, score, screen and write the report (:mod:`riskloco.studies.risk`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco.domains import check_count
from riskloco.io import check_output_dir, output_lock
from riskloco.studies.core.common import atomic_write_csv, atomic_write_text, check_out_dir
from riskloco.studies.core.configs import RiskStudy
from riskloco.studies.core.evaluate import EvalProtocol, get_protocol
from riskloco.studies.risk.evaluation import evaluate_runs
from riskloco.studies.risk.report import (
    frontier_section,
    plot_frontier,
    plot_tail,
    report_text,
    screen_section,
)
from riskloco.studies.risk.runs import RunSpec, run_specs, train_runs
from riskloco.studies.risk.screen import screen_frontier, screen_scores, world_replicates
from riskloco.studies.risk.summary import (
    dtilde_comparisons,
    dtilde_curves,
    family_tail_order,
    per_run_metrics,
    summarize_conditions,
)

__all__ = ["run", "run_risk_study"]


def run(cfg: RiskStudy) -> dict[str, Path]:
    """The dose-response study: PPO and CVaR-PPO at several alphas on equal budgets and the
    same worlds; does the lower tail order with alpha?"""
    run_specs(cfg.alphas, cfg.seeds)  # repeated alphas: before the folder is locked
    check_output_dir(cfg.out)
    with output_lock(cfg.out, label="riskloco study risk"):
        return run_risk_study(cfg)


def run_risk_study(
    study: RiskStudy,
    base: Any | None = None,
    protocol: str | EvalProtocol | None = None,
    progress: bool = True,
) -> dict[str, Path]:
    """Run the study (:mod:`riskloco.studies.risk`): train what is missing, evaluate every final policy
    on the same worlds, write ``risk_runs.csv``, ``risk_episodes.csv``,
    ``risk_summary.csv``, ``risk_comparisons.csv``, ``risk_order.csv``,
    ``risk_dtilde_curves.csv``, ``risk_dtilde_final.csv``, ``risk_tail.png``/``.svg`` and
    ``risk.md`` into ``study.out`` (with ``screen``: ``risk_screen.csv``,
    ``risk_screen_worlds.csv``, ``risk_screen_frontier.csv``,
    ``risk_screen_frontier_worlds.csv`` and ``risk_screen_frontier.png``/``.svg`` too).
    Returns the paths by kind.

    ``base``: the TrainConfig the missing runs start from (default: ``study.base``, else the
    Go2 task with ``study.num_envs`` worlds, everything else at its defaults, as ``riskloco train`` has
    it); ``protocol`` overrides ``study.protocol`` (e.g. a tiny :class:`EvalProtocol`).
    Every input is checked before any training or simulation.
    """
    specs, proto, out, base = _checked_inputs(study, base, protocol)
    runs_dir = out / "runs" if study.runs is None else Path(study.runs)
    runs = train_runs(
        specs,
        runs_dir,
        study.steps,
        base,
        train=study.train,
        progress=progress,
        strict=study.screen,
        records=None if study.records is None else Path(study.records),
        skip_unfinished=study.unfinished == "skip",
    )
    if runs.empty:
        raise ValueError(f"no run of the study is finished in {runs_dir}: nothing to evaluate")
    not_run = [s.name for s in specs if s.name not in set(runs["run"])]
    specs = [s for s in specs if s.name in set(runs["run"])]
    paths: dict[str, Path] = {"runs": atomic_write_csv(runs, out / "risk_runs.csv")}
    eps = evaluate_runs(
        runs,
        runs_dir,
        proto,
        study.variant,
        study.eval_seed,
        progress,
        env_cfg=base.env,
        scenes=study.screen,
        parts_dir=out / "eval_parts",
    )
    paths["episodes"] = atomic_write_csv(eps, out / "risk_episodes.csv")
    written, order = _summarise_and_write(
        study, specs, runs, runs_dir, eps, proto, base, out, not_run
    )
    paths.update(written)
    if progress:
        _print_order(order, paths["report"])
    return paths


def _checked_inputs(
    study: RiskStudy, base: Any | None, protocol: str | EvalProtocol | None
) -> tuple[list[RunSpec], EvalProtocol, Path, Any]:
    """:func:`run_risk_study`'s inputs checked before anything is trained or simulated: the
    runs, the evaluation protocol, the output folder and the base TrainConfig at the
    study's budget (default:
    the Go2 task with ``study.num_envs`` worlds). Raises ValueError naming the bad flag."""
    from riskloco.rl.config import Go2EnvConfig, TrainConfig

    specs = run_specs(
        study.alphas, study.seeds, study.candidates, study.train_dists, study.lam_maxes
    )
    check_count("--steps", study.steps)
    if study.n_boot < 100:
        raise ValueError(f"--n-boot must be >= 100, got {study.n_boot}")
    proto = get_protocol(protocol or study.protocol)
    out = check_out_dir(study.out)
    base = study.base if base is None else base
    if base is None:
        base = TrainConfig(env=Go2EnvConfig(num_envs=study.num_envs), total_steps=study.steps)
    base = replace(base, total_steps=study.steps)
    base.validate()
    return specs, proto, out, base


def _print_order(order: pd.DataFrame, report: Path) -> None:
    """The verdicts of the order table, one line per family and condition, and the report."""
    for r in order.to_dict("records"):
        fam = f" [{r['family']}]" if r.get("family") else ""
        print(
            f"[risk study]{fam} {r['condition']}: the lower tail {r['verdict']} with alpha "
            f"({r['adjacent differences']})"
        )
    print(f"[risk study] report: {report}")


def _summarise_and_write(
    study: RiskStudy,
    specs: Sequence[RunSpec],
    runs: pd.DataFrame,
    runs_dir: Path,
    eps: pd.DataFrame,
    proto: EvalProtocol,
    base: Any,
    out: Path,
    not_run: Sequence[str] = (),
) -> tuple[dict[str, Path], pd.DataFrame]:
    """Everything :func:`run_risk_study` writes after the evaluation: the summary, the
    comparisons, the order, the screen, the D~ curves, the figure and the report; returns
    the paths and the order table."""
    paths: dict[str, Path] = {}
    summary, comps = summarize_conditions(eps, study.n_boot, spawn_steps=study.spawn_steps)
    order = family_tail_order(comps, specs)
    screen = None
    if study.screen:
        world_reps = world_replicates(eps, study.n_boot, 0, study.spawn_steps)
        scores, pw = screen_scores(
            eps, specs, study.n_boot, study.spawn_steps, world_reps=world_reps
        )
        paths["screen"] = atomic_write_csv(scores, out / "risk_screen.csv")
        paths["screen_worlds"] = atomic_write_csv(pw, out / "risk_screen_worlds.csv")
        front, fpw = screen_frontier(
            eps, specs, study.n_boot, study.spawn_steps, world_reps=world_reps
        )
        paths["frontier"] = atomic_write_csv(front, out / "risk_screen_frontier.csv")
        paths["frontier_worlds"] = atomic_write_csv(fpw, out / "risk_screen_frontier_worlds.csv")
        if len(front):
            paths["frontier_figure"] = plot_frontier(scores, front, out / "risk_screen_frontier")[0]
        screen = screen_section(scores, pw, study) + frontier_section(front)
    paths["summary"] = atomic_write_csv(summary, out / "risk_summary.csv")
    paths["per_seed"] = atomic_write_csv(per_run_metrics(eps), out / "risk_per_seed.csv")
    paths["comparisons"] = atomic_write_csv(comps, out / "risk_comparisons.csv")
    paths["order"] = atomic_write_csv(order, out / "risk_order.csv")
    curves, finals, notes = dtilde_curves(runs, runs_dir)
    dcomp = dtilde_comparisons(finals)
    paths["dtilde_curves"] = atomic_write_csv(curves, out / "risk_dtilde_curves.csv")
    paths["dtilde_final"] = atomic_write_csv(finals, out / "risk_dtilde_final.csv")
    paths["figure"] = plot_tail(summary, finals, out / "risk_tail")[0]
    env_id = str(getattr(base.env, "id", "?"))
    paths["report"] = atomic_write_text(
        out / "risk.md",
        report_text(
            study,
            runs,
            proto,
            summary,
            comps,
            order,
            curves,
            finals,
            dcomp,
            notes,
            env_id,
            screen,
            not_run,
        ),
    )
    return paths, order

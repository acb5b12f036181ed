"""The dose-response study of the CVaR constraint: ``riskloco study risk``.

Does the risk level alpha shape the policy? PPO and CVaR-PPO at each alpha (default 0.05 and
0.25), ``seeds`` seeds each, all with the same budget of env steps and otherwise the same
training config, then every final policy evaluated on the same worlds.

Layout under ``out``: ``runs/<algo>_a<alpha>_s<seed>/`` (PPO: ``runs/ppo_s<seed>/``), each a
plain ``riskloco train`` run folder (``config.json``, ``metrics.csv``,
``checkpoints/last.pt``), so the runs can be trained beforehand with ``riskloco train
--runner.log-dir <out>/runs --runner.run-name <name>``. The study trains the runs that are
missing, resumes those with a ``last.pt`` short of the budget, and skips finished ones (a
``DONE`` file, or a ``last.pt`` at the budget), each through the sweep's trial runner
(:func:`riskloco.sweep.run_trial`, whose DONE marker records the config hash); a missing
CVaR-PPO run starts from its seed's PPO run at the end of lambda's warm-up, as a sweep's do
(:func:`riskloco.sweep.warmup_source`, docs/risk.md).

Reported, in ``risk.md`` with its CSVs and a figure:

* **over training**: CVaR_0.05 and CVaR_0.25 of D~ (the per-step return estimate the CVaR
  constraint acts on) from each run's ``metrics.csv`` (columns ``dtilde_cvar_0.05``,
  ``dtilde_cvar_0.25``, or ``risk/...``), mean over seeds with a Student t interval; the
  final value (last 10% of iterations) compared with PPO by a Welch interval over seeds
  (trainings share no worlds). Absent columns are reported as absent;
* **final policies**, on nominal-with-randomisation worlds (the training MDP at full
  command range) and on a mix of the perturbation worlds (the paper's eight scenarios, an
  equal share of the worlds each): mean episode return, CVaR_0.1 of episode return, fall
  rate, with paired intervals (the same worlds resampled jointly for every policy, a seed
  term across seeds: :mod:`riskloco.studies.core.stats`), and the paired differences between
  members;
* **the finding**: whether the lower tail orders with alpha (CVaR_0.1 of return: smaller
  alpha at least as good, strictly beyond the intervals for "orders"); if not, that is the
  finding, reported with the risk mechanism's logs (lambda, eta, share of D~ <= eta, the
  Lagrangian-to-surrogate gradient-norm ratio) that show why.

On the tiny env (``riskloco/Tiny-v0``, smoke runs) the perturbation mix is the tiny env with
a weaker and a stronger actuator and a smaller arena
(:data:`~riskloco.studies.risk.evaluation.TINY_PERTURBATIONS`); other envs have no
perturbation worlds (reported as n/a).

**The screen (docs/risk.md 'Screen')** adds three axes: ``candidates`` (named
estimator / multiplier settings, :data:`CANDIDATES`; ``NAME@DIST`` trains one on that
training distribution only), ``train_dists`` (``nominal``: the paper's randomisation;
``perturbed``: plus :data:`riskloco.envs.config.TRAINING_PERTURBATIONS`, PPO trained on each)
and ``lam_maxes``. Run folders of the default grid keep their names; the others add the
candidate, ``_lam<x>`` and ``_<dist>`` (``step-baseline_a0.05_perturbed_s0``,
``ppo_perturbed_s0``). With ``screen`` on the report scores every member against the PPO of its
own training distribution by the number stated in advance (:func:`screen_scores`), on the
perturbed worlds and, on the Go2, the ramp and grass scenes.

The modules, in the order the study runs them: :mod:`~riskloco.studies.risk.runs` (the
members, their configs, training), :mod:`~riskloco.studies.risk.evaluation` (the worlds,
the episodes, the cached parts), :mod:`~riskloco.studies.risk.summary` (paired metrics, the
order with alpha, D~ over training), :mod:`~riskloco.studies.risk.screen` (score, frontier,
decision), :mod:`~riskloco.studies.risk.report` (figures and ``risk.md``) and
:mod:`~riskloco.studies.risk.study` (``run(cfg)``, the whole study).
"""

from __future__ import annotations

from riskloco.studies.risk.evaluation import (
    SCREEN_SCENES,
    TINY_PERTURBATIONS,
    eval_conditions,
    eval_part_key,
    evaluate_runs,
)
from riskloco.studies.risk.report import (
    plot_frontier,
    plot_tail,
)
from riskloco.studies.risk.runs import (
    CANDIDATES,
    RECORD_FILES,
    TRAIN_DISTS,
    Candidate,
    RunSpec,
    copy_records,
    parse_candidate,
    run_specs,
    run_state,
    spec_config,
    train_env,
    train_runs,
)
from riskloco.studies.risk.screen import (
    SCREEN_METRIC,
    screen_decision,
    screen_frontier,
    screen_scores,
    world_replicates,
)
from riskloco.studies.risk.study import (
    run,
    run_risk_study,
)
from riskloco.studies.risk.summary import (
    METRICS,
    TAIL,
    dtilde_curves,
    family_tail_order,
    per_run_metrics,
    summarize_conditions,
    tail_order,
)

__all__ = [
    "CANDIDATES",
    "Candidate",
    "RECORD_FILES",
    "RunSpec",
    "TRAIN_DISTS",
    "copy_records",
    "parse_candidate",
    "run_specs",
    "run_state",
    "spec_config",
    "train_env",
    "train_runs",
    "SCREEN_SCENES",
    "TINY_PERTURBATIONS",
    "eval_conditions",
    "eval_part_key",
    "evaluate_runs",
    "METRICS",
    "TAIL",
    "dtilde_curves",
    "family_tail_order",
    "per_run_metrics",
    "summarize_conditions",
    "tail_order",
    "SCREEN_METRIC",
    "screen_decision",
    "screen_frontier",
    "screen_scores",
    "world_replicates",
    "plot_frontier",
    "plot_tail",
    "run",
    "run_risk_study",
]

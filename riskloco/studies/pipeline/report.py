"""The reproduction report: every study's table and figure with the paper's numbers and
claims beside this project's, and a check of each of the paper's findings against the
measured data: the effect size with its 95% interval, and a verdict.

Checks are symmetric: a difference whose interval contains 0 is a tie, whichever policy the
paper names, and a tie never counts for the paper. "X performs best" holds only when X is
ahead of every other policy beyond the intervals, is *partly* there when X is tied for best,
and does not hold when another policy is ahead of it. Robustness comparisons are paired
(the same worlds resampled jointly for every policy, with a seed term where a member has
several seeds: :mod:`riskloco.studies.core.stats`); training comparisons have no shared worlds
and use a Welch interval over seeds. A value that cannot be computed is reported as
undefined with the reason, never dropped.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.paper import (
    NEARLY_TWICE,
    PAPER_ARMS,
    PAPER_BANDIT,
    PAPER_BEST_ARM,
    PAPER_HARDWARE,
    ROBUST_SCENARIOS,
    SCENARIO_WINNERS,
    SLOWER_BASELINES,
    SMALL_ALPHA,
    TWICE_SCENARIOS,
)
from riskloco.studies.core.common import atomic_write_text, markdown_table
from riskloco.studies.core.stats import (
    Comparison,
    fmt_ci,
    replicate,
    seed_comparisons,
    welch_interval,
)

__all__ = [
    "HOLDS",
    "PARTLY",
    "NOT",
    "combine",
    "robustness_claims",
    "training_claims",
    "bandit_claims",
    "hardware_claims",
    "claim_checks",
    "write_report",
]

HOLDS, PARTLY, NOT, NA = "holds", "partly", "does not hold", "n/a (no data)"


def combine(verdicts: list[str]) -> str:
    """All parts hold: holds; none holds or is partly there: does not hold; else partly.
    Parts without data are left out (all without data: n/a)."""
    v = [x for x in verdicts if x != NA]
    if not v:
        return NA
    if all(x == HOLDS for x in v):
        return HOLDS
    if all(x == NOT for x in v):
        return NOT
    return PARTLY


def _side(c: Comparison, want: int = 1) -> str:
    """holds when the comparison goes the way the paper says beyond the interval, does not
    hold otherwise (a tie included: the data do not show it)."""
    if not c.defined:
        return NA
    return HOLDS if c.sign == want else NOT


def _word(c: Comparison) -> str:
    if not c.defined:
        return "undefined"
    return {1: f"{c.a} ahead", -1: f"{c.b} ahead", 0: "tie"}[c.sign]


def _row(finding: str, claim: str, effect: str, verdict: str, basis: str) -> dict:
    return {
        "finding": finding,
        "claim (paper)": claim,
        "measured effect (95% CI)": effect,
        "verdict": verdict,
        "basis": basis,
    }


# ------------------------------------------------------------------------- robustness


def _seed_by_seed(
    g: pd.DataFrame, metrics: list[str], a: str, b: str, n_boot: int, seed: int
) -> str:
    """:func:`riskloco.studies.core.stats.seed_comparisons` as text ("; per seed: seed 0:
    mean ..., ..."); empty with fewer than two seeds."""
    per = seed_comparisons(g, metrics, a, b, n_boot=n_boot, seed=seed)
    if not per:
        return ""
    return "; per seed: " + "; ".join(
        f"seed {s}: " + ", ".join(f"{c.metric} {c.text()}" for c in cs) for s, cs in per
    )


def robustness_claims(
    episodes: pd.DataFrame,
    cvar_col: str = "cvar_0.25",
    n_boot: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """The paper's robustness findings checked on the robustness study's episode table
    (``robustness_episodes.csv``), every comparison paired by world."""
    reps = {}
    groups = {}
    for scen, g in episodes.groupby("scenario", sort=False):
        reps[scen] = replicate(g, ["mean", cvar_col], n_boot=n_boot, seed=seed)
        groups[scen] = g
    rows = _small_alpha_rows(reps, groups, cvar_col, n_boot, seed)
    rows += _nearly_twice_rows(reps, cvar_col)
    winner_rows, bests = _winner_rows(reps)
    rows += winner_rows
    rows += _no_single_best_rows(reps, bests)
    return pd.DataFrame(rows)


#: how every robustness comparison is paired
_PAIRED = "paired by world (cluster bootstrap; seed term with several seeds)"


def _has(reps: dict, scen: str, *pols: str) -> bool:
    return scen in reps and all(p in reps[scen].policies for p in pols)


def _small_alpha_rows(
    reps: dict, groups: dict, cvar_col: str, n_boot: int, seed: int
) -> list[dict]:
    """:data:`riskloco.paper.ROBUST_SCENARIOS`: the smallest alpha ahead of PPO on mean and
    CVaR, one row per scenario and one for all of them."""
    small, rows, parts = SMALL_ALPHA, [], []
    for scen in ROBUST_SCENARIOS:
        claim = f"{scen}: {small} beats PPO on mean and CVaR"
        if not _has(reps, scen, small, "PPO"):
            rows.append(_row("small alpha more robust than PPO", claim, "no data", NA, _PAIRED))
            parts.append(NA)
            continue
        cm = reps[scen].compare("mean", small, "PPO")
        cc = reps[scen].compare(cvar_col, small, "PPO")
        v = combine([_side(cm), _side(cc)])
        parts.append(v)
        rows.append(
            _row(
                "small alpha more robust than PPO",
                claim,
                f"mean {cm.text()} ({_word(cm)}); {cvar_col} {cc.text()} ({_word(cc)})"
                + _seed_by_seed(groups[scen], ["mean", cvar_col], small, "PPO", n_boot, seed),
                v,
                f"{small} - PPO, {_PAIRED}",
            )
        )
    rows.append(
        _row(
            "small alpha more robust than PPO",
            "all four: Brownian, Delay, Rough, Push",
            "see the four rows above",
            combine(parts),
            "holds only if each scenario holds",
        )
    )
    return rows


def _nearly_twice_rows(reps: dict, cvar_col: str) -> list[dict]:
    """:data:`riskloco.paper.TWICE_SCENARIOS`: the smallest alpha's mean and CVaR at least
    :data:`riskloco.paper.NEARLY_TWICE` times PPO's, per scenario and in either."""
    small, rows, twice = SMALL_ALPHA, [], []
    for scen in TWICE_SCENARIOS:
        claim = f"{scen}: {small} has nearly twice PPO's mean and CVaR (ratio >= {NEARLY_TWICE:g})"
        if not _has(reps, scen, small, "PPO"):
            rows.append(_row("nearly twice", claim, "no data", NA, _PAIRED))
            twice.append(NA)
            continue
        rm = reps[scen].ratio("mean", small, "PPO", threshold=NEARLY_TWICE)
        rc = reps[scen].ratio(cvar_col, small, "PPO", threshold=NEARLY_TWICE)
        v = combine([_side(rm), _side(rc)])
        # point estimates past the threshold but intervals reaching below: partly
        if v == NOT and any(
            r.defined and r.estimate >= NEARLY_TWICE and r.sign == 0 for r in (rm, rc)
        ):
            v = PARTLY
        twice.append(v)
        rows.append(
            _row(
                "nearly twice",
                claim,
                f"ratio of means {rm.text()}; of {cvar_col} {rc.text()}",
                v,
                f"ratio {small} / PPO; holds when the interval lies above {NEARLY_TWICE:g}",
            )
        )
    rows.append(
        _row(
            "nearly twice",
            "in Brownian or Delay",
            "see the two rows above",
            HOLDS if HOLDS in twice else (PARTLY if PARTLY in twice else combine(twice)),
            "holds if either scenario holds",
        )
    )
    return rows


def _winner_rows(reps: dict) -> tuple[list[dict], dict[str, list[str]]]:
    """:data:`riskloco.paper.SCENARIO_WINNERS`: the named policy best by mean; also returns
    the best set of each scenario checked."""
    rows, bests = [], {}
    for scen, who in SCENARIO_WINNERS:
        claim = f"{scen}: {who} performs best"
        if not _has(reps, scen, who):
            rows.append(_row("scenario winners", claim, "no data", NA, _PAIRED))
            continue
        r = reps[scen]
        best = r.best_set("mean")
        bests[scen] = best
        others = [p for p in r.policies if p != who]
        if who not in best:
            v = NOT
        elif best == [who]:
            v = HOLDS
        else:
            v = PARTLY
        diffs = "; ".join(f"{who} - {p} {r.compare('mean', who, p).text()}" for p in others)
        rows.append(
            _row(
                "scenario winners",
                claim,
                f"best by mean: {', '.join(best)} (tied); {diffs}"
                if len(best) > 1
                else f"best by mean: {best[0]}; {diffs}",
                v,
                "holds: ahead of every other policy; partly: tied for best; "
                "does not hold: another policy ahead",
            )
        )
    return rows, bests


def _no_single_best_rows(reps: dict, bests: dict[str, list[str]]) -> list[dict]:
    """No single best policy: two scenarios (nominal aside) whose best sets share no policy
    (``bests``: the best sets already found; the other scenarios' are added)."""
    for scen, r in reps.items():
        bests.setdefault(scen, r.best_set("mean"))
    paper_scen = [s for s in bests if s != "nominal"]
    if len(paper_scen) < 2:
        return []
    common = set.intersection(*(set(bests[s]) for s in paper_scen))
    disjoint = [
        (a, b)
        for i, a in enumerate(paper_scen)
        for b in paper_scen[i + 1 :]
        if not set(bests[a]) & set(bests[b])
    ]
    if common:
        v, eff = NOT, f"{', '.join(sorted(common))} is tied for best in every scenario"
    elif disjoint:
        a, b = disjoint[0]
        v, eff = HOLDS, f"best in {a}: {', '.join(bests[a])}; in {b}: {', '.join(bests[b])}"
    else:
        v, eff = PARTLY, "no policy is best everywhere, but every two scenarios share one"
    return [
        _row(
            "no single best policy",
            "no policy is best in every scenario",
            eff,
            v,
            "best sets by mean (policies tied with the top one), paired by world",
        )
    ]


# --------------------------------------------------------------------------- training


def _per_seed(curves: pd.DataFrame, lo_frac: float, hi_frac: float) -> dict[str, list[float]]:
    """Per algorithm, per seed: mean training return over the env-step fraction
    ``[lo_frac, hi_frac]`` of that run."""
    out: dict[str, list[float]] = {}
    for algo, g in curves.groupby("algo", sort=False):
        vals = []
        for _, s in g.groupby("seed"):
            s = s.dropna(subset=["mean_return"])
            if s.empty:
                continue
            top = s["env_steps"].max()
            w = s[(s["env_steps"] >= lo_frac * top) & (s["env_steps"] <= hi_frac * top)]
            if len(w):
                vals.append(float(w["mean_return"].mean()))
        out[algo] = vals
    return out


def training_claims(curves: pd.DataFrame) -> pd.DataFrame:
    """The training findings on ``training_curves.csv`` (per-iteration training returns):
    early = mean over the first 25% of each run's env steps, final = the last 10%. Seeds
    are independent trainings (no shared worlds): Welch intervals over seeds."""
    early, final = _per_seed(curves, 0.0, 0.25), _per_seed(curves, 0.9, 1.0)
    rows = []
    basis = "Welch 95% interval over seeds (training runs share no worlds)"

    def diff(d: dict, a: str, b: str) -> tuple[Comparison, str]:
        if a not in d or b not in d or not d[a] or not d[b]:
            return Comparison("", a, b, "difference", math.nan, math.nan, math.nan), "no data"
        est, lo, hi, _ = welch_interval(d[a], d[b])
        c = Comparison("mean_return", a, b, "difference", est, lo, hi, 0.0, len(d[a]), len(d[b]))
        note = "" if c.defined else f" (interval needs >= 2 seeds each: {len(d[a])}, {len(d[b])})"
        return c, f"{fmt_ci(est, lo, hi)}{note}"

    ce, te = diff(early, "cvar-ppo", "ppo")
    cf, tf = diff(final, "cvar-ppo", "ppo")
    v_early = _side(ce, -1)
    v_final = NA if not cf.defined else (HOLDS if cf.sign == 0 else NOT)
    rows.append(
        _row(
            "training comparison",
            "CVaR-PPO learns more slowly than PPO at first",
            f"early return CVaR-PPO - PPO {te} ({_word(ce)})",
            v_early,
            basis,
        )
    )
    rows.append(
        _row(
            "training comparison",
            "CVaR-PPO ends close to PPO",
            f"final return CVaR-PPO - PPO {tf} ({_word(cf)})",
            v_final,
            basis + "; close = no difference beyond the interval",
        )
    )
    parts = [v_early, v_final]
    for algo in SLOWER_BASELINES:
        c, t = diff(early, algo, "ppo")
        v = _side(c, -1)
        parts.append(v)
        rows.append(
            _row(
                "training comparison",
                f"{algo} learns more slowly than PPO",
                f"early return {algo} - PPO {t} ({_word(c)})",
                v,
                basis,
            )
        )
    rows.append(
        _row("training comparison", "all of the above", "see the rows above", combine(parts), "")
    )
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- bandit


def bandit_claims(
    arm_means: pd.DataFrame, prob: pd.DataFrame, regret: pd.DataFrame
) -> pd.DataFrame:
    """The bandit findings per scene: which arm is best (in the bandit's own worlds, paired
    by world), the best arm's selection probability at the last step reported, the regret."""
    rows = []
    for scene, who in PAPER_BEST_ARM.items():
        ref = arm_means[arm_means["scene"] == scene]
        if ref.empty:
            rows.append(_row("bandit", f"{scene}: best arm {who}", "no data", NA, ""))
            continue
        best_set = list(ref.loc[ref["in_best_set"].astype(bool), "policy"])
        top = str(ref.loc[ref["mean"].idxmax(), "policy"])
        if who not in set(ref["policy"]):
            v = NA
        elif who not in best_set:
            v = NOT
        else:
            v = HOLDS if best_set == [who] else PARTLY
        rows.append(
            _row(
                "bandit",
                f"{scene}: the best arm is {who}",
                f"best set {', '.join(best_set)} (top {top}); "
                + "; ".join(
                    f"{p} {fmt_ci(m, lo, hi)}"
                    for p, m, lo, hi in zip(ref["policy"], ref["mean"], ref["lo"], ref["hi"])
                ),
                v,
                "mean block return of each arm alone in the bandit's worlds, paired by world",
            )
        )
        p = prob[prob["scene"] == scene].set_index("policy")
        steps = [c for c in p.columns if c.isdigit()]
        if not steps or not set(best_set) <= set(p.index):
            continue
        s, k = steps[-1], len(p)
        reg = regret[regret["scene"] == scene].iloc[-1]
        regrets = (
            f"regret {fmt_ci(reg['mean'], reg['lo'], reg['hi'], '.2f')}, selection-only "
            f"{fmt_ci(reg['selection_mean'], reg['selection_lo'], reg['selection_hi'], '.2f')}, "
            f"uniform choice {reg['uniform_selection']:.2f}"
        )
        claim = f"{scene}: the bandit comes to prefer the best arm"
        if len(best_set) == k:
            rows.append(
                _row("bandit", claim, f"every arm is tied for best: nothing to prefer; {regrets}",
                     NA, "the arms' means cannot be told apart in the bandit's worlds")
            )  # fmt: skip
            continue
        # the share of the best set (its members cannot be told apart) against uniform choice
        share = float(p.loc[best_set, s].sum())
        lo = float(p.loc[best_set, f"{s}_lo"].sum()) if len(best_set) == 1 else float("nan")
        uniform = len(best_set) / k
        # symmetric: a share whose interval reaches uniform choice is a tie, and a tie (or a
        # share without an interval) does not count for the paper
        if len(best_set) == 1:
            v = HOLDS if np.isfinite(lo) and lo > uniform else NOT
            what = (
                f"{best_set[0]}: {fmt_ci(share, lo, float(p.loc[best_set[0], f'{s}_hi']), '.2f')}"
            )
        else:
            v = NOT
            what = (
                f"{' + '.join(best_set)} (tied for best): {share:.3f} (no interval for a sum, "
                "so not shown above uniform)"
            )
        rows.append(
            _row(
                "bandit",
                claim,
                f"selection probability at step {s} of {what} (uniform {uniform:.2f}); {regrets}",
                v,
                "holds when the best arm's share (interval over trials) lies above uniform choice",
            )
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- hardware


def hardware_claims(
    trials: pd.DataFrame,
    variant: str,
    limits: dict[str, float] | None = None,
    n_boot: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """The paper's hardware findings (:data:`riskloco.paper.PAPER_HARDWARE`) checked on a
    hardware study's trial table (``hardware_trials_<variant>.csv``), among the paper's three
    policies (:data:`riskloco.paper.PAPER_ARMS`).

    Trial ``i`` of a scene is the same world for every policy, so each comparison is paired
    by trial (a cluster bootstrap over trials, with the seed term where a policy has several
    seeds) and each training seed's own paired difference is printed beside the pooled one.
    "X is best" holds when X alone is in the best set (ahead of the others beyond the
    intervals), is partly there when X is tied for best, and does not hold otherwise (the
    same rule as the bandit's best arm). Completion times exist only for completed trials:
    they are compared on the trials that every compared policy and seed completed. Share and
    time intervals lie within what the quantity can take (``limits``: ``{scene: time limit
    in s}``; :mod:`riskloco.studies.core.stats`)."""
    from riskloco.studies.hardware import quantity_bounds

    rows: list[dict] = []
    finding = f"hardware ({variant})"
    basis = "paired by trial (cluster bootstrap over trials; seed term with several seeds)"
    for scene, col, who, higher, claim in PAPER_HARDWARE:
        g = trials[(trials["scene"] == scene) & trials["policy"].isin(PAPER_ARMS)]
        pols = set(g["policy"])
        if g.empty or who not in pols or len(pols) < 2:
            rows.append(_row(finding, f"{scene}: {claim}", "no data", NA, basis))
            continue
        extra = ""
        if col == "completion_s":
            done = g["success"].astype(bool).groupby(g["trial"]).all()
            keep = set(done.index[done.to_numpy()])
            g = g[g["trial"].isin(keep)]
            extra = f"; on the {len(keep)} trials every policy and seed completed"
            if len(keep) < 2:
                rows.append(
                    _row(finding, f"{scene}: {claim}", "fewer than 2 trials completed by all",
                         NA, basis)
                )  # fmt: skip
                continue
        ep = g.assign(
            **{"return": g[col].astype(float), "terminated": False, "world": g["trial"]}
        ).drop(columns="scene")
        bounds = quantity_bounds(col, (limits or {}).get(scene))
        reps = replicate(ep, ["mean"], n_boot=n_boot, seed=seed, bounds=bounds)
        best = reps.best_set("mean", higher_is_better=higher)
        v = (HOLDS if best == [who] else PARTLY) if who in best else NOT
        fmt = ".2f"
        parts = []
        for p in reps.policies:
            if p == who:
                continue
            c = reps.compare("mean", who, p)
            per = seed_comparisons(ep, ["mean"], who, p, n_boot=n_boot, seed=seed, bounds=bounds)
            seeds = "; ".join(f"seed {k}: {cs[0].text(fmt)}" for k, cs in per)
            parts.append(
                f"{who} - {p} {c.text(fmt)} ({_word(c)})" + (f" [per seed: {seeds}]" if per else "")
            )
        values = ", ".join(f"{p} {reps.value('mean', p):.2f}" for p in reps.policies)
        rows.append(
            _row(
                finding,
                f"{scene}: {claim}",
                f"tied at the {'top' if higher else 'bottom'} in {col}: {', '.join(best)} "
                f"({values}){extra}; " + "; ".join(parts),
                v,
                f"{who} against the paper's other policies, {basis}",
            )
        )
    return pd.DataFrame(rows)


def claim_checks(
    out: Path, cvar_col: str | None = None, hardware_limits: dict[str, float] | None = None
) -> pd.DataFrame:
    """Every finding of the paper checked on the files of a reproduction in ``out``
    (training/, robustness/, hardware/, bandit/); missing studies give ``n/a`` rows.
    ``hardware_limits``: ``{scene: time limit in s}`` the hardware study ran with (bounds
    its time intervals)."""
    out = Path(out)
    frames = []
    curves = out / "training" / "training_curves.csv"
    if curves.is_file():
        frames.append(training_claims(pd.read_csv(curves)))
    eps = out / "robustness" / "robustness_episodes.csv"
    if eps.is_file():
        e = pd.read_csv(eps)
        frames.append(robustness_claims(e, cvar_col or "cvar_0.25"))
    for variant in ("fast", "accurate"):
        hw = out / "hardware" / f"hardware_trials_{variant}.csv"
        if hw.is_file():
            frames.append(hardware_claims(pd.read_csv(hw), variant, hardware_limits))
    am = out / "bandit" / "bandit_arm_means.csv"
    pr = out / "bandit" / "bandit_selection_probability.csv"
    rg = out / "bandit" / "bandit_regret.csv"
    if am.is_file() and pr.is_file() and rg.is_file():
        a = pd.read_csv(am)
        if "in_best_set" in a.columns:
            frames.append(bandit_claims(a, pd.read_csv(pr), pd.read_csv(rg)))
    if not frames:
        return pd.DataFrame(
            columns=["finding", "claim (paper)", "measured effect (95% CI)", "verdict", "basis"]
        )
    return pd.concat(frames, ignore_index=True)


def _read(p: Path) -> str:
    return p.read_text() if p.is_file() else f"_(missing: {p.name})_\n"


def write_report(out: Path, scale) -> Path:
    """``REPORT.md`` in ``out``: the claim checks, then every study's report."""
    out = Path(out)
    from riskloco.studies.hardware import TASKS, scene_limits

    scale_t = float(getattr(scale, "hardware_limit_scale", 1.0))
    limits = {s: t * scale_t for s, t in scene_limits(TASKS).items()}
    checks = claim_checks(out, hardware_limits=limits)
    claims_csv = out / "claims.csv"
    from riskloco.studies.core.common import atomic_write_csv

    atomic_write_csv(checks, claims_csv)
    lines = [
        f"# riskloco reproduction report (scale `{scale.name}`)",
        "",
        "Every number below was measured by `riskloco reproduce` on this project's MuJoCo Go2; the",
        "paper's numbers (Isaac Lab in simulation, a real Go2 for the hardware study) stand beside",
        "them where the paper gives numbers.",
        "",
        "## Checks of the paper's claims (each finding, measured)",
        "",
        "Effect sizes with 95% intervals. A difference whose interval contains 0 is a tie and",
        "never counts for the paper, whichever policy it names: `holds` = the data show it,",
        "`partly` = some parts or a tie for best, `does not hold` = a tie or the opposite.",
        "Robustness comparisons are paired by world; training ones use Welch intervals over",
        "seeds. Also in `claims.csv`.",
        "",
        markdown_table(checks) if len(checks) else "_(no study results yet)_",
        "",
        "## 1. Training comparison (paper: figure 'Training performance at alpha = 0.25')",
        "",
        "Paper: CVaR-PPO learns more slowly at first and ends close to PPO; CPPO is unstable and",
        "slower to converge; capped PPO and DPPO learn more slowly (they de-emphasise successes).",
        "",
        _read(out / "training" / "training.md")
        .replace("# Training comparison", "")
        .replace("](training_performance", "](training/training_performance"),
        "## 2. Robustness (paper: figure 'Performance with different alpha-level')",
        "",
        "![robustness](robustness/robustness.png)",
        "",
        _read(out / "robustness" / "robustness.md").replace("# Robustness study", ""),
        "## 3. Hardware study as sim-to-sim scenes (paper: table 'Policy performance across three environments')",
        "",
        _read(out / "hardware" / "hardware_fast.md").replace("# ", "### "),
        _read(out / "hardware" / "hardware_accurate.md").replace("# ", "### "),
        "## 4. Online selection (paper: table 'Selection probability by timestep', figures of",
        "cumulative selection and regret)",
        "",
        "Paper (real Go2, EB-UCB, T = 10; the share at one step over 7 trials):",
        "",
        markdown_table(PAPER_BANDIT),
        "",
        _read(out / "bandit" / "bandit.md")
        .replace("# Bandit study: online policy selection", "This project:")
        .replace("](cumulative_selection", "](bandit/cumulative_selection")
        .replace("](regret_", "](bandit/regret_"),
    ]
    risk = out / "risk" / "risk.md"
    if risk.is_file():  # the dose-response step (not a study of the paper)
        lines += [
            "",
            "## 5. Dose response (this project's study: does the lower tail order with alpha?)",
            "",
            risk.read_text()
            .replace("# Dose response: does the CVaR level shape the policy?", "")
            .replace("\n### ", "\n#### ")
            .replace("\n## ", "\n### ")
            .replace("](risk_tail", "](risk/risk_tail"),
        ]
    findings = out / "FINDINGS.md"
    if findings.is_file():  # the developers' reading of the data, kept beside the numbers
        lines += ["", findings.read_text()]
    return atomic_write_text(out / "REPORT.md", "\n".join(lines))

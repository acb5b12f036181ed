"""The reproduction report: every study's table and figure with the paper's numbers and
claims beside this project's, and a check of each claim against the measured data."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from riskloco.studies.common import atomic_write_text, markdown_table

PAPER_BANDIT = pd.DataFrame(
    [
        ("flat", "alpha=0.05", 0.10, 0.11, 0.10, 0.00),
        ("flat", "alpha=0.25", 0.20, 0.19, 0.10, 0.00),
        ("flat", "PPO", 0.70, 0.70, 0.80, 1.00),
        ("ramp", "alpha=0.05", 0.07, 0.05, 0.05, 0.00),
        ("ramp", "alpha=0.25", 0.38, 0.75, 0.77, 1.00),
        ("ramp", "PPO", 0.54, 0.20, 0.17, 0.00),
        ("grass", "alpha=0.05", 0.15, 0.10, 0.00, 0.00),
        ("grass", "alpha=0.25", 0.50, 0.53, 0.75, 0.53),
        ("grass", "PPO", 0.34, 0.37, 0.25, 0.47),
    ],
    columns=["scene", "policy", "1250", "2500", "3750", "5000"],
)


def _read(p: Path) -> str:
    return p.read_text() if p.is_file() else f"_(missing: {p.name})_\n"


def _compare(a: float, a_ci: float, b: float, b_ci: float) -> str:
    """'yes' when a > b beyond the 95% intervals, 'no' when b > a beyond them, else a tie."""
    if a - b > a_ci + b_ci:
        return "yes"
    if b - a > a_ci + b_ci:
        return "no"
    return "tie (95% CIs overlap)"


def robustness_claims(summary: pd.DataFrame, cvar_col: str = "cvar_0.25") -> pd.DataFrame:
    """The paper's robustness claims, each checked on the measured summary (differences
    smaller than the summed 95% half-widths count as ties)."""

    def val(pol, scen, col):
        r = summary[(summary["policy"] == pol) & (summary["scenario"] == scen)]
        if not len(r):
            return float("nan"), float("nan")
        ci = f"{col}_ci"
        return float(r[col].iloc[0]), float(r[ci].iloc[0]) if ci in r else 0.0

    def best(scen, col):
        g = summary[summary["scenario"] == scen]
        if not len(g):
            return "n/a", ""
        i = g[col].idxmax()
        top, ci = g.loc[i, col], g.loc[i, f"{col}_ci"] if f"{col}_ci" in g else 0.0
        close = [
            p
            for p, v, c in zip(g["policy"], g[col], g.get(f"{col}_ci", 0.0))
            if p != g.loc[i, "policy"] and top - v <= ci + c
        ]
        return g.loc[i, "policy"], (f" (tied with {', '.join(close)})" if close else "")

    rows = []
    for scen in ("brownian", "delay", "rough", "push"):
        (a, ai), (p, pi) = val("alpha=0.05", scen, "mean"), val("PPO", scen, "mean")
        (ac, aci), (pc, pci) = val("alpha=0.05", scen, cvar_col), val("PPO", scen, cvar_col)
        m, c = _compare(a, ai, p, pi), _compare(ac, aci, pc, pci)
        rows.append(
            {
                "claim (paper)": f"{scen}: alpha=0.05 beats PPO on mean and CVaR",
                "measured (95% CI)": f"mean {a:.2f}±{ai:.2f} vs {p:.2f}±{pi:.2f}; CVaR {ac:.2f}±{aci:.2f} vs {pc:.2f}±{pci:.2f}",
                "holds here": f"mean: {m}; CVaR: {c}",
            }
        )
    for scen in ("brownian", "delay"):
        (a, _), (p, _) = val("alpha=0.05", scen, "mean"), val("PPO", scen, "mean")
        (ac, _), (pc, _) = val("alpha=0.05", scen, cvar_col), val("PPO", scen, cvar_col)
        r, rc = (a / p if p else float("nan")), (ac / pc if pc else float("nan"))
        rows.append(
            {
                "claim (paper)": f"{scen}: alpha=0.05 has nearly twice PPO's mean and CVaR",
                "measured (95% CI)": f"ratio of means {r:.2f}, of CVaRs {rc:.2f}",
                "holds here": "yes" if min(r, rc) >= 1.7 else "no",
            }
        )
    for scen, who in (
        ("friction", "alpha=0.25"),
        ("jitter", "alpha=0.25"),
        ("gain", "PPO"),
        ("incline", "PPO"),
    ):
        b, tie = best(scen, "mean")
        holds = "yes" if b == who else ("tie" if who in tie else "no")
        rows.append(
            {
                "claim (paper)": f"{scen}: {who} performs best",
                "measured (95% CI)": f"best by mean: {b}{tie}",
                "holds here": holds,
            }
        )
    return pd.DataFrame(rows)


def write_report(out: Path, scale) -> Path:
    out = Path(out)
    lines = [
        f"# riskloco reproduction report (scale `{scale.name}`)",
        "",
        "Every number below was measured by `riskloco reproduce` on this project's MuJoCo Go2; the",
        "paper's numbers (Isaac Lab in simulation, a real Go2 for the hardware study) stand beside",
        "them where the paper gives numbers. Claims are checked automatically from the data files.",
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
    ]
    summ = out / "robustness" / "robustness_summary.csv"
    if summ.is_file():
        s = pd.read_csv(summ)
        cv = (
            "cvar_0.25"
            if "cvar_0.25" in s.columns
            else next(c for c in s.columns if c.startswith("cvar_"))
        )
        lines += ["Checks of the paper's claims:", "", markdown_table(robustness_claims(s, cv)), ""]
    lines += [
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
        "Paper (real Go2, EB-UCB, T = 10):",
        "",
        markdown_table(PAPER_BANDIT),
        "",
        _read(out / "bandit" / "bandit.md")
        .replace("# Bandit study: online policy selection", "This project:")
        .replace("](cumulative_selection", "](bandit/cumulative_selection")
        .replace("](regret_", "](bandit/regret_"),
    ]
    findings = out / "FINDINGS.md"
    if findings.is_file():  # the developers' reading of the data, kept beside the numbers
        lines += ["", findings.read_text()]
    return atomic_write_text(out / "REPORT.md", "\n".join(lines))

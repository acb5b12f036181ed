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


def robustness_claims(summary: pd.DataFrame, cvar_col: str = "cvar_0.25") -> pd.DataFrame:
    """The paper's robustness claims, each checked on the measured summary."""

    def val(pol, scen, col):
        r = summary[(summary["policy"] == pol) & (summary["scenario"] == scen)]
        return float(r[col].iloc[0]) if len(r) else float("nan")

    def best(scen, col):
        g = summary[summary["scenario"] == scen]
        return g.loc[g[col].idxmax(), "policy"] if len(g) else "n/a"

    rows = []
    for scen in ("brownian", "delay", "rough", "push"):
        a, p = val("alpha=0.05", scen, "mean"), val("PPO", scen, "mean")
        ac, pc = val("alpha=0.05", scen, cvar_col), val("PPO", scen, cvar_col)
        rows.append(
            {
                "claim (paper)": f"{scen}: alpha=0.05 beats PPO on mean and CVaR",
                "measured": f"mean {a:.2f} vs {p:.2f}; CVaR {ac:.2f} vs {pc:.2f}",
                "holds here": "yes"
                if (a > p and ac > pc)
                else ("partly" if (a > p or ac > pc) else "no"),
            }
        )
    for scen in ("brownian", "delay"):
        a, p = val("alpha=0.05", scen, "mean"), val("PPO", scen, "mean")
        ratio = a / p if p else float("nan")
        rows.append(
            {
                "claim (paper)": f"{scen}: alpha=0.05 has nearly twice PPO's mean",
                "measured": f"ratio {ratio:.2f}",
                "holds here": "yes" if ratio >= 1.7 else "no",
            }
        )
    for scen, who in (
        ("friction", "alpha=0.25"),
        ("jitter", "alpha=0.25"),
        ("gain", "PPO"),
        ("incline", "PPO"),
    ):
        b = best(scen, "mean")
        rows.append(
            {
                "claim (paper)": f"{scen}: {who} performs best",
                "measured": f"best by mean: {b}",
                "holds here": "yes" if b == who else "no",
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
    return atomic_write_text(out / "REPORT.md", "\n".join(lines))

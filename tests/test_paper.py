"""riskloco.paper: the paper's published numbers in one module, read (not copied) by the
studies, the claim checks and the reports."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import riskloco.bandit.analysis as analysis
import riskloco.studies.bandit_study as bandit_study
import riskloco.studies.hardware as hardware
import riskloco.studies.pipeline.report as report
from riskloco import paper

PKG = Path(paper.__file__).resolve().parent


def test_hardware_table_has_the_papers_nine_rows():
    t = paper.PAPER_TABLE
    assert len(t) == 9
    assert list(t.columns) == [
        "scene",
        "policy",
        "paper time/TTL (s)",
        "paper succ (%)",
        "paper reward/s",
    ]
    assert {(s, p) for s, p in zip(t["scene"], t["policy"])} == {
        (s, p) for s in ("flat", "ramp", "grass") for p in paper.PAPER_ARMS
    }
    # a few cells as printed in table "Policy performance across three environments"
    cell = t.set_index(["scene", "policy"])
    assert cell.loc[("flat", "alpha=0.05"), "paper time/TTL (s)"] == "18.0 ± 5.0"
    assert cell.loc[("ramp", "PPO"), "paper succ (%)"] == "30"
    assert cell.loc[("grass", "alpha=0.25"), "paper reward/s"] == "1.14 ± 0.32"


def test_bandit_table_matches_the_steps_and_arms():
    t = paper.PAPER_BANDIT
    assert len(t) == 9
    assert list(t.columns[2:]) == [str(s) for s in paper.PAPER_STEPS]
    # each scene's shares at a step sum to 1 (up to the paper's rounding)
    sums = t.groupby("scene")[[str(s) for s in paper.PAPER_STEPS]].sum()
    assert ((sums - 1.0).abs() <= 0.02).all().all()
    # the best arm per scene is the one with the largest share at the last step
    last = str(paper.PAPER_STEPS[-1])
    for scene, who in paper.PAPER_BEST_ARM.items():
        g = t[t["scene"] == scene]
        assert g.loc[g[last].idxmax(), "policy"] == who


def test_the_studies_read_the_papers_objects_not_copies():
    assert hardware.PAPER_TABLE is paper.PAPER_TABLE
    assert report.PAPER_BANDIT is paper.PAPER_BANDIT
    assert report.PAPER_HARDWARE is paper.PAPER_HARDWARE
    # one tuple of arms: the hardware claims and the bandit study's arms
    assert report.PAPER_ARMS is paper.PAPER_ARMS
    assert bandit_study.PAPER_ARMS is paper.PAPER_ARMS
    # one tuple of steps: the bandit study and the analysis default
    assert bandit_study.PAPER_STEPS is paper.PAPER_STEPS
    assert analysis.PAPER_STEPS is paper.PAPER_STEPS
    default = analysis.selection_probability.__defaults__[0]
    assert default is paper.PAPER_STEPS
    # the hardware findings name only the paper's arms
    assert {who for _, _, who, _, _ in paper.PAPER_HARDWARE} <= set(paper.PAPER_ARMS)


def _assigned_names(path: Path) -> set[str]:
    """Names bound at module level in ``path`` (assignments, annotated assignments)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in tree.body:
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    names.add(n.id)
    return names


def test_no_other_module_defines_the_papers_names():
    published = set(paper.__all__)
    offenders = []
    for f in sorted(PKG.rglob("*.py")):
        if f == Path(paper.__file__).resolve():
            continue
        clash = _assigned_names(f) & published
        if clash:
            offenders.append(f"{f.relative_to(PKG.parent)}: {', '.join(sorted(clash))}")
    assert not offenders, "defined outside riskloco/paper.py:\n" + "\n".join(offenders)


def test_no_module_writes_the_step_tuple_out():
    # the grep the brief asks for: PAPER_STEPS is assigned in riskloco/paper.py only, and the
    # tuple (1250, 2500, 3750, 5000) is written out nowhere else
    pattern = re.compile(r"PAPER_STEPS\s*=[^=]|1250,\s*2500,\s*3750,\s*5000")
    hits = [
        str(f.relative_to(PKG.parent))
        for f in sorted(PKG.rglob("*.py"))
        if pattern.search(f.read_text())
    ]
    assert hits == ["riskloco/paper.py"]


def test_paper_imports_nothing_of_riskloco():
    tree = ast.parse(Path(paper.__file__).read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module.split(".")[0])
    assert mods <= {"__future__", "numpy", "pandas"}


def test_every_value_says_where_in_the_paper_it_stands():
    # each public name is preceded by a `#:` comment
    lines = Path(paper.__file__).read_text().splitlines()
    for name in paper.__all__:
        i = next(k for k, x in enumerate(lines) if x.startswith(f"{name} ="))
        assert lines[i - 1].startswith("#:"), name

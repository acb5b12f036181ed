"""The robustness study writes its data, figure and report; the best policy per scenario."""

from __future__ import annotations

import pandas as pd
import pytest

from riskloco.studies.core.evaluate import EPISODE_COLUMNS, EvalProtocol
from riskloco.studies.robustness import best_per_scenario, run_robustness

TINY = EvalProtocol("tiny", num_envs=4, num_steps=30, episode_steps=15)
SCENARIOS = ["nominal", "push"]


def test_run_robustness_writes_everything(family, tmp_path):
    ckpts = [family["ppo"], family["a0.05_s1"], family["a0.05_s2"], family["a0.25"]]
    paths = run_robustness(
        ckpts, SCENARIOS, tmp_path, protocol=TINY, cvar_alpha=0.25, progress=False
    )
    assert set(paths) == {"episodes", "summary", "figure", "figure_svg", "report"}
    for p in paths.values():
        assert p.is_file() and p.stat().st_size > 0 and p.parent == tmp_path
    # nothing half-written left behind (per_policy/ holds each policy's episodes for reuse)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [p.name for p in paths.values()] + ["per_policy"]
    )
    assert len(list((tmp_path / "per_policy").glob("*.csv"))) == len(ckpts)

    ep = pd.read_csv(paths["episodes"])
    assert list(ep.columns) == list(EPISODE_COLUMNS)
    assert set(ep["scenario"]) == set(SCENARIOS)
    summ = pd.read_csv(paths["summary"])
    assert len(summ) == 3 * len(SCENARIOS)  # PPO, alpha=0.05 (2 seeds), alpha=0.25
    assert {"mean", "mean_ci", "cvar_0.1", "cvar_0.25", "fall_rate"} <= set(summ.columns)
    assert (summ["cvar_0.25"] <= summ["mean"] + 1e-12).all()
    assert summ.set_index(["policy", "scenario"]).loc[("alpha=0.05", "push"), "seeds"] == 2

    assert paths["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths["figure_svg"].suffix == ".svg" and b"<svg" in paths["figure_svg"].read_bytes()

    md = paths["report"].read_text()
    assert "# Robustness study" in md and "## Best policy per scenario" in md
    assert "## The risk knob" not in md  # no member is a level of a conditioned network
    section = md.split("## Best policy per scenario", 1)[1].split("\n## ", 1)[0]
    table = [ln for ln in section.strip().splitlines() if ln.startswith("|")]
    header, rows = table[0], table[2:]
    assert "best by mean" in header and "best by CVaR_0.25" in header
    assert "tied with it (mean)" in header  # the policies the data cannot rank
    assert "## Paired differences against PPO" in md and "mean − PPO" in md
    assert [r.split("|")[1].strip() for r in rows] == SCENARIOS
    for r in rows:
        cells = [c.strip() for c in r.split("|")[1:-1]]
        assert cells[1] in {"PPO", "alpha=0.05", "alpha=0.25"}
        # the named best really has the highest mean in that scenario
        s = summ[summ["scenario"] == cells[0]]
        assert s.set_index("policy").loc[cells[1], "mean"] == s["mean"].max()


def test_best_per_scenario_breaks_ties_by_family_order():
    summ = pd.DataFrame(
        {
            "scenario": ["a", "a", "a", "b", "b"],
            "policy": ["PPO", "alpha=0.25", "alpha=0.05", "PPO", "alpha=0.05"],
            "mean": [1.0, 1.0, 0.5, 2.0, float("nan")],
        }
    )
    best = best_per_scenario(summ, "mean")
    assert best.to_dict("list") == {
        "scenario": ["a", "b"],
        "policy": ["alpha=0.25", "PPO"],
        "mean": [1.0, 2.0],
    }


def test_bad_output_or_level_fail_before_simulating(family, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(ValueError, match="regular file"):
        run_robustness([family["ppo"]], ["nominal"], f / "out", protocol=TINY, progress=False)
    with pytest.raises(ValueError, match="cvar_alpha"):
        run_robustness(
            [family["ppo"]], ["nominal"], tmp_path / "o", protocol=TINY, cvar_alpha=1.5,
            progress=False,
        )  # fmt: skip
    assert not (tmp_path / "o").exists()


def test_a_rerun_reuses_each_policys_episodes_and_they_do_not_depend_on_the_others(
    family, tmp_path, monkeypatch
):
    """A policy's episodes are the same whether it is evaluated alone or with others (the
    worlds are rebuilt from the seed for each policy), so a rerun, an interrupted study or a
    family with a member added reuses what was evaluated; another setting is evaluated anew."""
    import riskloco.studies.robustness as rob

    a, b = family["ppo"], family["a0.25"]
    both = run_robustness([a, b], SCENARIOS, tmp_path / "both", protocol=TINY, progress=False)
    alone = run_robustness([b], SCENARIOS, tmp_path / "alone", protocol=TINY, progress=False)
    e_both, e_alone = pd.read_csv(both["episodes"]), pd.read_csv(alone["episodes"])
    pd.testing.assert_frame_equal(
        e_both[e_both["checkpoint"] == str(b)].reset_index(drop=True), e_alone
    )
    calls = []
    real = rob.evaluate
    monkeypatch.setattr(
        rob, "evaluate", lambda ck, *x, **k: calls.append(list(ck)) or real(ck, *x, **k)
    )
    again = run_robustness([b, a], SCENARIOS, tmp_path / "both", protocol=TINY, progress=False)
    assert calls == []  # both reused
    e_again = pd.read_csv(again["episodes"])
    assert list(dict.fromkeys(e_again["checkpoint"])) == [str(b), str(a)]  # the order asked
    pd.testing.assert_frame_equal(
        e_again[e_again["checkpoint"] == str(a)].reset_index(drop=True),
        e_both[e_both["checkpoint"] == str(a)].reset_index(drop=True),
    )
    run_robustness([a], SCENARIOS, tmp_path / "both", protocol=TINY, seed=1, progress=False)
    assert calls == [[a]]  # other worlds: evaluated


def test_one_conditioned_checkpoint_at_several_alphas_is_several_policies(
    conditioned, tmp_path, monkeypatch
):
    """``CKPT@0.05`` and ``CKPT@1`` are two members: each evaluated at its own level (the
    network's actions differ), each kept under its own key and reused on a rerun."""
    import riskloco.studies.robustness as rob

    specs = [f"{conditioned}@0.05", f"{conditioned}@1"]
    paths = run_robustness(specs, ["nominal"], tmp_path, protocol=TINY, progress=False)
    ep = pd.read_csv(paths["episodes"])
    assert list(dict.fromkeys(ep["checkpoint"])) == specs
    low, one = (ep[ep["checkpoint"] == s]["return"].to_numpy() for s in specs)
    assert len(low) == len(one) > 0 and not (low == one).all()  # alpha reached the network
    assert len(list((tmp_path / "per_policy").glob("*.csv"))) == 2
    # the knob: the one network's fall rate and mean at each level, figure and report
    assert paths["knob"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = paths["report"].read_text()
    knob = md.split("## The risk knob", 1)[1].split("\n## ", 1)[0]
    mean_rows = [r for r in knob.split("Mean return:", 1)[1].splitlines() if r.startswith("|")]
    assert "alpha=0.05" in mean_rows[0] and "alpha=1" in mean_rows[0]
    cells = [c.strip() for c in mean_rows[2].split("|")[1:-1]]
    assert cells[0] == "nominal"
    summ = pd.read_csv(paths["summary"]).set_index("policy")
    assert cells[1].startswith(f"{summ.loc['alpha-dppo alpha=0.05', 'mean']:.3f}")
    assert cells[2].startswith(f"{summ.loc['alpha-dppo', 'mean']:.3f}")
    calls = []
    real = rob.evaluate
    monkeypatch.setattr(
        rob, "evaluate", lambda ck, *x, **k: calls.append(list(ck)) or real(ck, *x, **k)
    )
    run_robustness(specs[::-1], ["nominal"], tmp_path, protocol=TINY, progress=False)
    assert calls == []


def test_the_knob_is_levels_of_one_file_not_a_family_of_files():
    from riskloco.studies.core.knob import knob_levels

    def eps(rows):
        return pd.DataFrame(rows, columns=["checkpoint", "policy", "algo", "alpha"])

    one = eps([("c.pt@0.05", "alpha-dppo alpha=0.05", "alpha-dppo", 0.05),
               ("c.pt@1", "alpha-dppo", "alpha-dppo", 1.0),
               ("ppo.pt", "PPO", "ppo", 1.0)])  # fmt: skip
    assert knob_levels(one) == {"alpha-dppo alpha=0.05": 0.05, "alpha-dppo": 1.0}
    files = eps([("a.pt", "alpha-dppo alpha=0.05", "alpha-dppo", 0.05),
                 ("b.pt", "alpha-dppo", "alpha-dppo", 1.0)])  # fmt: skip
    two = eps([("a.pt@0.05", "x alpha=0.05", "alpha-dppo", 0.05),
               ("b.pt@1", "y", "alpha-dppo", 1.0)])  # fmt: skip
    single = eps([("a.pt@0.05", "x alpha=0.05", "alpha-dppo", 0.05)])
    assert knob_levels(files) == knob_levels(two) == knob_levels(single) == {}

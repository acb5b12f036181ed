"""alpha-DPPO's per-bin training logs read back from TensorBoard, kept as records, drawn and
summarised for the alpha study's report."""

from __future__ import annotations

import pandas as pd

from riskloco.studies.alpha_training import (
    CURVES_FILE,
    bin_curves,
    plot_bin_curves,
    run_curves,
    window_table,
)


def _write(folder, steps_values, tag="alpha/b0/return"):
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(str(folder))
    for step, v in steps_values:
        w.add_scalar(tag, v, step)
    w.close()


def test_a_resumed_runs_repeated_iterations_keep_the_last_value(tmp_path):
    import time

    pd.DataFrame({"iteration": [1, 2, 3, 4], "env_steps": [10, 20, 30, 40]}).to_csv(
        tmp_path / "metrics.csv", index=False
    )
    _write(tmp_path, [(1, 1.0), (2, 1.0), (3, 1.0)])  # interrupted after iteration 3...
    time.sleep(1.1)  # (event file names carry the second they were opened)
    _write(tmp_path, [(3, 2.0), (4, 2.0)])  # ...resumed from iteration 2's checkpoint
    _write(tmp_path, [(4, 7.0)], tag="loss/value")  # other tags are not read
    df = bin_curves(tmp_path)
    assert df["iteration"].tolist() == [1, 2, 3, 4] and set(df["bin"]) == {0}
    assert df["return"].tolist() == [1.0, 1.0, 2.0, 2.0]
    assert df["env_steps"].tolist() == [10, 20, 30, 40]
    assert bin_curves(tmp_path / "nothing") is None


def test_a_trained_runs_bins_are_read_kept_drawn_and_summarised(tmp_path):
    """A real alpha-DPPO run (the synthetic choice env, TensorBoard on) logs the per-bin tags
    the reader expects; the curves are kept in the records and read from there once the run
    folder has no event files."""
    from riskloco.envs import make_batched
    from riskloco.rl.config import (
        AlphaDPPOConfig,
        PolicyConfig,
        PPOConfig,
        RunnerConfig,
        TrainConfig,
        env_config,
    )
    from riskloco.rl.runner import Runner

    cfg = TrainConfig(
        algo="alpha-dppo",
        total_steps=6 * 8 * 32,
        env=env_config("riskloco/RiskChoice-v0", num_envs=32),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8),
        alpha_dppo=AlphaDPPOConfig(num_quantiles=8),
        runner=RunnerConfig(progress=False, tensorboard=True),
    )
    run = tmp_path / "alpha-dppo_robust_s0"
    Runner(make_batched(cfg.env.id, 32, cfg.seed), cfg, run).learn()
    df = run_curves(run, tmp_path / "records")
    assert df is not None and df["iteration"].max() == 6 and df["bin"].nunique() >= 2
    assert df[["return", "falls", "episodes"]].notna().all().all()
    assert df["env_steps"].tolist() == (df["iteration"] * 32 * 8).tolist()
    kept = tmp_path / "records" / CURVES_FILE
    assert kept.is_file()
    for f in run.glob("events.out.tfevents.*"):
        f.unlink()
    again = run_curves(run, tmp_path / "records")
    pd.testing.assert_frame_equal(again, df, check_dtype=False)
    png = plot_bin_curves({"s0": df}, tmp_path / "curves", smooth=2)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = window_table({"s0": df}, window=3 * 32 * 8)
    last = df[df["iteration"] > 3]
    for _, r in table.iterrows():
        assert r["return_last"] == last[last["bin"] == r["bin"]]["return"].mean()

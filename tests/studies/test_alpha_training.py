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


def _write(folder, rows, purge_step=None):
    """rows: (tag, step, value); one event file, opened as the trainer's logger opens a
    resumed run's (``purge_step``: the first iteration it logs again)."""
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(str(folder), purge_step=purge_step)
    for tag, step, v in rows:
        w.add_scalar(tag, v, step)
    w.close()


def test_a_resumed_run_keeps_what_its_resumed_timeline_logged(tmp_path):
    """Interrupted after iteration 3, resumed from iteration 1's checkpoint: iterations 2-3
    are logged again, and what the lost timeline logged there (bin 1, which the resumed one
    did not reach) is dropped, as TensorBoard shows it."""
    import time

    pd.DataFrame({"iteration": [1, 2, 3, 4], "env_steps": [10, 20, 30, 40]}).to_csv(
        tmp_path / "metrics.csv", index=False
    )
    lost = [("alpha/b0/return", i, 1.0) for i in (1, 2, 3)]
    _write(tmp_path, lost + [("alpha/b1/return", i, 5.0) for i in (2, 3)])
    time.sleep(1.1)  # (event file names carry the second they were opened)
    _write(tmp_path, [("alpha/b0/return", i, 2.0) for i in (2, 3, 4)], purge_step=2)
    _write(tmp_path, [("loss/value", 4, 7.0)])  # other tags are not read
    df = bin_curves(tmp_path)
    assert df["iteration"].tolist() == [1, 2, 3, 4] and set(df["bin"]) == {0}
    assert df["return"].tolist() == [1.0, 2.0, 2.0, 2.0]
    assert df["env_steps"].tolist() == [10, 20, 30, 40]
    assert bin_curves(tmp_path / "nothing") is None


def test_a_run_restored_elsewhere_puts_its_earlier_curves_first(tmp_path):
    """The curves kept with a resume checkpoint (iterations 1-2) and the restored run's own
    logs (iterations 3-4, overriding any overlap) make one history."""
    from riskloco.io import atomic_write_csv

    pd.DataFrame({"iteration": [3, 4], "env_steps": [30, 40]}).to_csv(
        tmp_path / "metrics.csv", index=False
    )
    earlier = pd.DataFrame({"iteration": [1, 2, 3], "env_steps": [10, 20, 30], "bin": 0,
                            "return": [1.0, 1.5, 9.0]})  # fmt: skip
    atomic_write_csv(earlier, tmp_path / CURVES_FILE)
    _write(tmp_path, [("alpha/b0/return", i, 2.0) for i in (3, 4)], purge_step=3)
    df = run_curves(tmp_path, tmp_path / "rec")
    assert df["iteration"].tolist() == [1, 2, 3, 4]
    assert df["return"].tolist() == [1.0, 1.5, 2.0, 2.0]
    assert pd.read_csv(tmp_path / "rec" / CURVES_FILE)["iteration"].tolist() == [1, 2, 3, 4]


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

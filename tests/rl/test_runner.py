import json
import signal
from dataclasses import replace

import pytest
import torch

from riskloco.rl.algorithms import REGISTRY
from riskloco.rl.checkpoint import FORMAT, load_checkpoint, load_policy
from riskloco.rl.config import TrainConfig, config_from_dict, config_to_dict
from riskloco.rl.runner import Runner, train
from riskloco.rl.storage import NonFiniteError

from .conftest import SignalAt, assert_learns_tiny_reach, params_vector, small_cfg, tiny_env


@pytest.mark.parametrize("algo", sorted(REGISTRY))
@pytest.mark.parametrize("env_id", ["riskloco/Tiny-v0", "riskloco/RiskChoice-v0"])
def test_every_algorithm_runs(algo, env_id):
    cfg = small_cfg(algo, env_id=env_id, iters=3)
    r = Runner(tiny_env(cfg), cfg, None)
    r.learn()
    assert r.iteration == 3 and r.env_steps == 3 * 8 * 16
    h = r.history[-1]
    for k in (
        "loss/surrogate",
        "loss/value",
        "policy/kl",
        "policy/learning_rate",
        "perf/steps_per_s",
    ):
        assert k in h and h[k] == h[k]
    assert torch.isfinite(params_vector(r.model)).all()
    if algo in ("cvar-ppo", "cppo"):
        assert {"risk/eta", "risk/lambda", "risk/beta"} <= set(h)


def test_same_seed_same_parameters_and_different_seed_differs():
    def run(seed):
        cfg = small_cfg("cvar-ppo", iters=3, seed=seed)
        r = Runner(tiny_env(cfg), cfg, None)
        r.learn()
        return params_vector(r.model), r.algo.state

    a, sa = run(0)
    b, sb = run(0)
    c, _ = run(1)
    assert torch.equal(a, b) and sa == sb
    assert not torch.equal(a, c)


@pytest.mark.parametrize("algo", ["cvar-ppo", "dppo", "capped-ppo", "cppo"])
def test_resume_equals_uninterrupted(tmp_path, algo):
    cfg = small_cfg(algo, iters=6, runner={"save_interval": 3, "log_dir": str(tmp_path)})
    full = Runner(tiny_env(cfg), cfg, tmp_path / "full")
    full.learn()
    half = Runner(tiny_env(cfg), cfg, tmp_path / "split")
    half.learn(3)
    ck = tmp_path / "split" / "checkpoints" / "ckpt_000003.pt"
    assert ck.exists()
    torch.manual_seed(1234)  # garbage the global RNG: resume must restore it
    resumed = Runner(tiny_env(cfg), cfg, tmp_path / "split")
    resumed.load(ck)
    assert resumed.iteration == 3
    resumed.learn()
    assert resumed.iteration == 6
    assert torch.equal(params_vector(full.model), params_vector(resumed.model))
    assert full.algo.lr == resumed.algo.lr
    assert full.algo.algo_state() == resumed.algo.algo_state()
    assert torch.equal(full.algo.obs_norm.mean, resumed.algo.obs_norm.mean)


def test_train_resume_via_config(tmp_path):
    cfg = small_cfg(
        "cvar-ppo", iters=4, runner={"save_interval": 2, "log_dir": str(tmp_path), "run_name": "a"}
    )
    run_dir = train(cfg, env_factory=tiny_env)
    ref = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    cfg_b = replace(cfg, total_steps=cfg.total_steps // 2, runner=replace(cfg.runner, run_name="b"))
    b_dir = train(cfg_b, env_factory=tiny_env)
    cfg_c = replace(
        cfg,
        runner=replace(cfg.runner, run_name=None, resume=str(b_dir / "checkpoints" / "last.pt")),
    )
    c_dir = train(cfg_c, env_factory=tiny_env)
    assert c_dir == b_dir  # resumes into the checkpoint's run folder
    got = load_checkpoint(c_dir / "checkpoints" / "last.pt")
    assert got["iteration"] == 4
    for k, v in ref["model"].items():
        assert torch.equal(v, got["model"][k]), k


def test_run_folder_checkpoint_and_roundtrip(tmp_path):
    cfg = small_cfg(
        "cvar-ppo",
        iters=2,
        runner={"save_interval": 1, "log_dir": str(tmp_path), "tensorboard": True},
    )
    run_dir = train(cfg, env_factory=tiny_env)
    assert (run_dir / "config.json").exists()
    assert list(run_dir.glob("events.out.tfevents.*"))
    assert (run_dir / "checkpoints" / "ckpt_000001.pt").exists()
    saved = json.loads((run_dir / "config.json").read_text())
    assert config_from_dict(saved["config"]) == replace(
        cfg, runner=replace(cfg.runner, run_name=run_dir.name)
    )
    ck = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert ck["format"] == FORMAT and ck["algo"] == "cvar-ppo" and ck["iteration"] == 2
    for key in (
        "model",
        "optimizer",
        "obs_normalizer",
        "value_normalizer",
        "algo_state",
        "env_steps",
        "rng",
        "config",
        "env_spec",
    ):
        assert key in ck
    assert set(ck["rng"]) == {"torch", "numpy", "python"}
    assert ck["env_spec"]["num_obs"] == 4 and ck["env_spec"]["env_id"] == "riskloco/Tiny-v0"
    # restoring into a fresh runner gives identical actions and risk state
    r2 = Runner(tiny_env(cfg), cfg, None)
    r2.load(ck)
    assert r2.algo.state.to_dict() == ck["algo_state"]["lagrangian"]
    pol = load_policy(run_dir / "checkpoints" / "last.pt")
    obs = torch.randn(7, 4)
    with torch.no_grad():
        ref = r2.model.act_mean(r2.algo.obs_norm(obs))
    assert torch.equal(pol(obs), ref)
    assert pol.alpha == 0.25 and pol.algo == "cvar-ppo" and pol.env_spec["num_actions"] == 2
    assert pol.name == run_dir.name


def test_config_dict_roundtrip_and_alpha_property():
    cfg = TrainConfig()
    assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    assert TrainConfig(algo="ppo").alpha == 1.0
    assert cfg.ppo.num_steps == 24 and cfg.ppo.num_epochs == 3 and cfg.ppo.num_minibatches == 4
    assert cfg.policy.hidden_dims == (128, 128, 128) and cfg.risk.lagrangian.lam_max == 0.25


def test_tyro_parses_train_config():
    tyro = pytest.importorskip("tyro")
    cfg = tyro.cli(
        TrainConfig,
        args=[
            "--algo",
            "dppo",
            "--risk.alpha",
            "0.1",
            "--policy.hidden-dims",
            "256",
            "256",
            "256",
            "--risk.lagrangian.lam-max",
            "0.5",
            "env:tiny",
        ],
    )
    assert (
        cfg.algo == "dppo" and cfg.risk.alpha == 0.1 and cfg.policy.hidden_dims == (256, 256, 256)
    )
    assert cfg.risk.lagrangian.lam_max == 0.5 and cfg.env.id == "riskloco/Tiny-v0"


class _NaNAfter:
    """Wraps a tiny env and returns NaN observations after k steps."""

    def __init__(self, env, k):
        self.env, self.k, self.n = env, k, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, a):
        self.n += 1
        out = list(self.env.step(a))
        if self.n > self.k:
            out[0] = out[0] * float("nan")
            out[1] = out[1] * float("nan")
        return tuple(out)


def test_nan_guard_stops_and_keeps_last_good_checkpoint(tmp_path):
    cfg = small_cfg("cvar-ppo", iters=10, runner={"save_interval": 1})
    env = _NaNAfter(tiny_env(cfg), k=2 * 8)  # two clean iterations
    r = Runner(env, cfg, tmp_path / "run")
    with pytest.raises(NonFiniteError, match="last good checkpoint"):
        r.learn()
    assert r.iteration == 2
    ck = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert ck["iteration"] == 2
    assert all(torch.isfinite(v).all() for v in ck["model"].values())
    assert not (tmp_path / "run" / "checkpoints" / "ckpt_000003.pt").exists()


def test_nan_loss_raises():
    cfg = small_cfg("ppo", iters=2)
    r = Runner(tiny_env(cfg), cfg, None)
    with torch.no_grad():
        r.model.critic[0].weight[0, 0] = float("nan")
    with pytest.raises(NonFiniteError):
        r.learn()


def test_ctrl_c_saves_then_exits(tmp_path):
    cfg = small_cfg("cvar-ppo", iters=50, runner={"save_interval": 100})
    r = Runner(SignalAt(tiny_env(cfg), k=8 + 3), cfg, tmp_path / "run")  # inside iteration 2
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        r.learn()
    ck = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert ck["iteration"] == 2 == r.iteration
    assert signal.getsignal(signal.SIGINT) is before  # whatever was in force (SIG_IGN too)


def test_learning_threshold_tiny_reach():
    cfg = small_cfg("ppo", num_envs=64, iters=40, num_steps=16)
    assert_learns_tiny_reach(cfg)


def test_metrics_csv_rows_and_history_that_cannot_be_rewritten(tmp_path):
    """One metrics row per iteration; resuming a numbered checkpoint older than the run's
    newest is refused in its own folder (nothing changes there) and branches into a new
    folder with --runner.run-name: the branch records its parent and starts with the
    parent's rows up to the branch point."""
    import json

    import pandas as pd

    from riskloco.rl.config import PolicyConfig, PPOConfig, RunnerConfig, TinyEnvConfig, TrainConfig
    from riskloco.rl.runner import train
    from riskloco.rl.runs import HistoryError

    cfg = TrainConfig(
        algo="ppo",
        total_steps=4 * 16 * 8,
        env=TinyEnvConfig(num_envs=8),
        policy=PolicyConfig(hidden_dims=(8,)),
        ppo=PPOConfig(num_steps=16, num_epochs=1, num_minibatches=1),
        runner=RunnerConfig(
            save_interval=2,
            log_dir=str(tmp_path),
            run_name="m",
            tensorboard=False,
            progress=False,
        ),
    )
    run = train(cfg)
    m = pd.read_csv(run / "metrics.csv")
    assert list(m["iteration"]) == [1, 2, 3, 4]
    assert (m["env_steps"] == m["iteration"] * 16 * 8).all()
    before = {f.name: f.read_bytes() for f in sorted(run.rglob("*")) if f.is_file()}
    older = run / "checkpoints" / "ckpt_000002.pt"
    cfg2 = replace(cfg, total_steps=3 * 16 * 8, runner=replace(cfg.runner, resume=str(older)))
    with pytest.raises(HistoryError, match=r"iteration 2.*reached iteration 4.*overwrite"):
        train(cfg2)
    assert {f.name: f.read_bytes() for f in sorted(run.rglob("*")) if f.is_file()} == before
    # a branch: a new folder, its parent recorded, the parent's history up to iteration 2
    branch = train(replace(cfg2, runner=replace(cfg2.runner, run_name="m2")))
    assert branch == tmp_path / "m2"
    parent = json.loads((branch / "parent.json").read_text())
    assert parent["parent_checkpoint"] == str(older.absolute()) and parent["iteration"] == 2
    assert parent["parent_run"] == str(run.absolute()) and len(parent["checkpoint_sha256"]) == 64
    b = pd.read_csv(branch / "metrics.csv")
    assert list(b["iteration"]) == [1, 2, 3]
    assert b.iloc[:2].equals(m.iloc[:2])  # the parent's rows, as they were
    assert {f.name: f.read_bytes() for f in sorted(run.rglob("*")) if f.is_file()} == before
    # a second branch into a folder that now holds a run is refused too
    with pytest.raises(HistoryError, match="branch needs a new folder"):
        train(replace(cfg2, runner=replace(cfg2.runner, run_name="m2")))


class _DiesAt:
    """An env that raises at its k-th step (a run killed between two checkpoints)."""

    def __init__(self, env, k):
        self.env, self.k, self.n = env, k, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, a):
        self.n += 1
        if self.n == self.k:
            raise RuntimeError("killed")
        return self.env.step(a)


def test_a_killed_runs_tail_is_superseded_not_lost(tmp_path):
    """A run killed after its last checkpoint has metrics rows (and TensorBoard points) past
    it. Resuming last.pt gives one row per iteration again, with no duplicate TensorBoard
    point, and the superseded rows are kept in metrics.superseded.csv: no row is lost."""
    import pandas as pd
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = small_cfg(
        "cvar-ppo",
        iters=4,
        runner={
            "save_interval": 2,
            "log_dir": str(tmp_path),
            "run_name": "tb",
            "tensorboard": True,
        },
    )
    run = tmp_path / "tb"
    r = Runner(_DiesAt(tiny_env(cfg), 3 * 8 + 1), cfg, run)  # dies in iteration 4
    with pytest.raises(RuntimeError, match="killed"):
        r.learn()
    tail = pd.read_csv(run / "metrics.csv")
    assert list(tail["iteration"]) == [1, 2, 3]  # iteration 3 logged, not saved
    assert load_checkpoint(run / "checkpoints" / "last.pt")["iteration"] == 2
    cfg2 = replace(cfg, runner=replace(cfg.runner, resume=str(run / "checkpoints" / "last.pt")))
    train(cfg2, env_factory=tiny_env)  # 3-4 again
    m = pd.read_csv(run / "metrics.csv")
    assert list(m["iteration"]) == [1, 2, 3, 4]
    aside = pd.read_csv(run / "metrics.superseded.csv")
    assert list(aside["iteration"]) == [3]
    assert aside.iloc[0].equals(tail.iloc[2])
    acc = EventAccumulator(str(run))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("loss/surrogate")]
    assert steps == [1, 2, 3, 4], steps


# ----------------------------------------------------------------------------- #11 / #12 / #13


def test_sigterm_saves_like_ctrl_c_and_names_the_checkpoint(tmp_path):
    from riskloco.rl.runner import TrainingInterrupted

    cfg = small_cfg("cvar-ppo", iters=50, runner={"save_interval": 100})
    r = Runner(SignalAt(tiny_env(cfg), 8 + 3, signal.SIGTERM), cfg, tmp_path / "run")
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as ei:
        r.learn()
    last = tmp_path / "run" / "checkpoints" / "ckpt_000002.pt"
    assert ei.value.signum == signal.SIGTERM and ei.value.checkpoint == last
    assert str(last) in str(ei.value) and "SIGTERM" in str(ei.value)
    assert load_checkpoint(last)["iteration"] == 2 == r.iteration
    assert signal.getsignal(signal.SIGTERM) is before


def test_run_folder_lock_refuses_a_second_writer(tmp_path):
    from riskloco.rl.runner import RunFolderLocked, run_folder_lock

    cfg = small_cfg("ppo", iters=1)
    run = tmp_path / "same"
    with run_folder_lock(run):
        r = Runner(tiny_env(cfg), cfg, run)
        with pytest.raises(RunFolderLocked, match=r"in use by another training \(pid \d+\)"):
            r.learn()
        assert not (run / "config.json").exists()  # refused before writing anything
    Runner(tiny_env(cfg), cfg, run).learn()  # released: the folder is usable again
    assert (run / "checkpoints" / "last.pt").exists()


def test_cli_exits_2_on_a_locked_run_folder(tmp_path, capsys):
    from riskloco.cli import main
    from riskloco.rl.runner import run_folder_lock

    args = ["train", "env:tiny", "--env.num-envs", "8", "--steps", "200", "--algo", "ppo"]
    args += ["--runner.log-dir", str(tmp_path), "--runner.run-name", "x", "--runner.no-progress"]
    with run_folder_lock(tmp_path / "x"):
        assert main(args) == 2
    assert "in use by another training" in capsys.readouterr().err


def test_every_iteration_logs_the_risk_mechanism_to_csv_and_tensorboard(tmp_path):
    """Issue #11 item 1: lambda, eta, beta, VaR and CVaR_alpha of D~, the share of D~ <= eta and
    the Lagrangian/surrogate gradient-norm ratio on every iteration, in metrics.csv and
    TensorBoard (the ratio is 0, not missing, while lambda = 0); the monitoring CVaRs of D~
    for PPO too."""
    import math

    import pandas as pd
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from riskloco.rl.risk import LagrangianConfig

    cols = ["lambda", "eta", "beta", "dtilde_var", "dtilde_cvar", "share_below_eta"]
    cols += ["grad_norm_ratio", "dtilde_cvar_0.05", "dtilde_cvar_0.25"]
    tags = ["risk/lambda", "risk/eta", "risk/beta", "risk/dtilde_var", "risk/dtilde_cvar"]
    tags += ["risk/share_below_eta", "risk/grad_norm_ratio", "risk/dtilde_cvar_0.05"]
    runs = {}
    for name, algo, lam0 in (("zero", "cvar-ppo", 0.0), ("on", "cvar-ppo", 0.1), ("ppo", "ppo", 0)):
        cfg = small_cfg(
            algo,
            env_id="riskloco/RiskChoice-v0",
            iters=4,
            risk={"lagrangian": LagrangianConfig(lam_init=lam0)},
            runner={"log_dir": str(tmp_path), "run_name": name, "tensorboard": True},
        )
        runs[name] = train(cfg, env_factory=tiny_env)
    for name in ("zero", "on"):
        m = pd.read_csv(runs[name] / "metrics.csv")
        assert list(m["iteration"]) == [1, 2, 3, 4]
        for c in cols:
            assert m[c].map(math.isfinite).all(), (name, c, m[c].tolist())
        assert m["share_below_eta"].between(0, 1).all()
        assert (m["dtilde_cvar"] <= m["dtilde_var"] + 1e-9).all()
        acc = EventAccumulator(str(runs[name]))
        acc.Reload()
        for tag in tags:
            assert [e.step for e in acc.Scalars(tag)] == [1, 2, 3, 4], (name, tag)
    zero = pd.read_csv(runs["zero"] / "metrics.csv")
    on = pd.read_csv(runs["on"] / "metrics.csv")
    assert zero["grad_norm_ratio"].iloc[0] == 0.0  # lambda was 0 for the first batch
    assert (on["grad_norm_ratio"] > 0).all()
    ppo = pd.read_csv(runs["ppo"] / "metrics.csv")
    assert ppo["dtilde_cvar_0.05"].map(math.isfinite).all()
    assert ppo["lambda"].isna().all() and ppo["grad_norm_ratio"].isna().all()


class _Recorder:
    """Wraps a tiny env; records reset seeds, state loads and the final critic obs."""

    def __init__(self, env, exact=True, scale_episode=1.0):
        self.env, self.calls, self.finals = env, [], []
        self.supports_exact_resume = exact
        self.scale_episode = scale_episode

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None):
        self.calls.append(("reset", seed))
        return self.env.reset(seed=seed)

    def load_state_dict(self, s):
        self.calls.append(("load_state_dict",))
        return self.env.load_state_dict(s)

    def step(self, a):
        out = self.env.step(a)
        info = out[5]
        self.finals.append((out[4].clone(), info["final_critic_obs"].clone(), out[1].clone()))
        if "episode" in info:
            info["episode"] = {
                **info["episode"],
                "return": info["episode"]["return"] * self.scale_episode,
            }
        return out


def test_inexact_resume_loads_env_state_before_fresh_episodes(tmp_path):
    cfg = small_cfg("cppo", iters=2, runner={"save_interval": 2})
    Runner(tiny_env(cfg), cfg, tmp_path / "r").learn()
    env = _Recorder(tiny_env(cfg), exact=False)
    r = Runner(env, cfg, None)
    r.algo.run_ret.fill_(3.0)
    r.load(tmp_path / "r" / "checkpoints" / "last.pt")
    # state (RNG streams, curriculum) first, then new episodes drawn from it without a reseed
    assert env.calls == [("load_state_dict",), ("reset", None)]
    assert float(r.algo.run_ret.abs().sum()) == 0.0  # per-env running returns restart


def test_episode_statistics_come_from_the_env_info(tmp_path):
    cfg = small_cfg("ppo", iters=3, env_id="riskloco/Tiny-v0")
    env = _Recorder(tiny_env(cfg, max_steps=5), scale_episode=1000.0)
    r = Runner(env, cfg, None)
    r.learn()
    ref = Runner(tiny_env(cfg, max_steps=5), cfg, None)
    ref.learn()
    a = [h["train/mean_episode_return"] for h in r.history]
    b = [h["train/mean_episode_return"] for h in ref.history]
    assert a == pytest.approx([1000.0 * v for v in b], rel=1e-5)  # what info says, not re-summed


def test_time_out_bootstraps_with_the_critic_at_the_final_state():
    """Drive the algorithm's four calls by hand: at a time-out the stored final value is the
    critic at info['final_critic_obs'] (the state the episode ended in), not at the next obs
    (the new episode's first state), and GAE uses it."""
    from riskloco.rl.storage import compute_gae

    # no obs normalisation: its statistics move during collection, the critic must not
    cfg = small_cfg("ppo", num_envs=4, num_steps=8, ppo={"normalize_obs": False})
    env = _Recorder(tiny_env(cfg, max_steps=3))
    r = Runner(env, cfg, None)
    algo = r.algo
    obs, cobs, _ = env.reset(seed=0)
    for _ in range(8):
        a = algo.act(obs, cobs)
        obs, cobs, rew, term, trunc, info = env.step(a)
        algo.process_env_step(rew, term, trunc, info)
    algo.compute_returns(cobs)
    ro = algo.storage.data
    assert bool(ro.truncated.any())
    with torch.no_grad():
        for t, (trunc, fc, next_c) in enumerate(env.finals):
            for i in trunc.nonzero().flatten().tolist():
                v_final = algo.critic_units(fc[i : i + 1])[0, 0]
                v_next = algo.critic_units(next_c[i : i + 1])[0, 0]
                assert ro.final_values[t, i].item() == pytest.approx(v_final.item(), abs=1e-6)
                assert abs(v_final - v_next).item() > 1e-6  # the test can tell them apart
    adv, _ = compute_gae(
        ro.rewards,
        ro.values,
        ro.terminated,
        ro.truncated,
        ro.last_values,
        ro.final_values,
        cfg.ppo.gamma,
        cfg.ppo.gae_lambda,
    )
    t, i = [int(x) for x in ro.truncated.nonzero()[0]]
    delta = ro.rewards[t, i] + cfg.ppo.gamma * ro.final_values[t, i] - ro.values[t, i]
    assert adv[t, i].item() == pytest.approx(delta.item(), abs=1e-5)  # trace cut, bootstrapped


def test_lambda_warmup_inside_the_algorithm():
    from riskloco.rl.risk import LagrangianConfig

    def hist(warmup):
        lcfg = LagrangianConfig(lam_init=0.2, lam_warmup_iters=warmup, lr_lam=0.5)
        cfg = small_cfg("cvar-ppo", iters=5, risk={"lagrangian": lcfg})
        r = Runner(tiny_env(cfg), cfg, None)
        r.learn()
        return r.history

    h0, h3 = hist(0), hist(3)
    assert "loss/lagrangian" in h0[0]  # without a warm-up the term acts from iteration 1
    for h in h3[:3]:  # warm-up: lambda 0 and no Lagrangian term, whatever lam_init
        assert h["risk/lambda"] == 0.0 and "loss/lagrangian" not in h
    assert any(h["risk/lambda"] > 0 for h in h3[3:]), [h["risk/lambda"] for h in h3]


@pytest.mark.parametrize("scale", ["advantage_std", "none"])
def test_penalty_scale(scale):
    from types import SimpleNamespace

    from riskloco.rl.algorithms import make_algorithm
    from riskloco.rl.risk import LagrangianConfig

    lcfg = LagrangianConfig(init_from_first_batch=False, eta_init=2.0, lam_init=0.1)
    cfg = small_cfg(
        "cvar-ppo", alpha=0.5, ppo={"gamma": 0.5}, risk={"lagrangian": lcfg, "penalty_scale": scale}
    )
    algo = make_algorithm(cfg, 4, 4, 2, 1)
    term = torch.tensor([[False], [True], [False], [False]])
    no = torch.zeros(4, 1, dtype=torch.bool)
    ro = SimpleNamespace(
        rewards=torch.ones(4, 1),
        terminated=term,
        truncated=no,
        last_values=torch.tensor([5.0]),
        final_values=torch.zeros(4, 1),
    )
    adv = torch.tensor([[0.01], [-0.02], [0.03], [0.0]])  # Go2-sized advantages
    pr = algo.process_rollout(ro, adv, adv)
    raw = torch.tensor([0.5, 0.5, 0.0, 0.0])  # eta 2 - D~ 1.5 on the first piece
    want = raw / adv.std() if scale == "advantage_std" else raw
    assert pr.penalty[:, 0].tolist() == pytest.approx(want.tolist(), rel=1e-5)


@pytest.mark.parametrize("name", ["ppo", "cvar_ppo_a0.25", "cvar_ppo_a0.05"])
def test_shipped_checkpoints_load_and_resume(name):
    from pathlib import Path

    import riskloco.policies
    from riskloco.rl.config import config_from_dict

    path = Path(riskloco.policies.__file__).parent / f"{name}.pt"
    pol = load_policy(path)
    assert pol(torch.zeros(3, pol.env_spec["num_obs"])).shape == (3, pol.env_spec["num_actions"])
    ck = load_checkpoint(path)
    cfg = config_from_dict(ck["config"])
    cfg = replace(
        cfg,
        env=replace(cfg.env, num_envs=8),
        total_steps=(int(ck["iteration"]) + 1) * cfg.ppo.num_steps * 8,
        ppo=replace(cfg.ppo, num_minibatches=2),
        runner=replace(cfg.runner, progress=False, tensorboard=False),
    )
    env = cfg.make_env()
    try:
        r = Runner(env, cfg, None)
        r.load(ck)
        assert torch.equal(r.algo.obs_norm.mean, ck["obs_normalizer"]["mean"])
        r.learn(1)
    finally:
        env.close()
    assert r.iteration == int(ck["iteration"]) + 1 and torch.isfinite(params_vector(r.model)).all()


def test_go2_resume_continues_the_env_random_stream_and_curriculum(tmp_path):
    from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig

    cfg = TrainConfig(
        algo="cvar-ppo",
        total_steps=2 * 8 * 8,
        env=Go2EnvConfig(num_envs=8),
        policy=PolicyConfig(hidden_dims=(16,)),
        ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=2),
        runner=RunnerConfig(log_dir=str(tmp_path), run_name="g", tensorboard=False, progress=False),
    )
    run = train(cfg)
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    saved = ck["env_state"]
    assert "rng" in saved and "curriculum" in saved
    env = cfg.make_env()
    ref = cfg.make_env()
    try:
        r = Runner(env, cfg, None)
        r.load(ck)
        # the stream continues from the saved state (then the fresh episodes' draws) ...
        ref.load_state_dict(saved)
        ref.reset(seed=None)
        assert torch.equal(env.gen.get_state(), ref.gen.get_state())
        assert env.state_dict()["curriculum"] == saved["curriculum"]
        # ... instead of restarting from the seed
        fresh = cfg.make_env()
        fresh.reset(seed=cfg.seed)
        assert not torch.equal(env.gen.get_state(), fresh.gen.get_state())
        fresh.close()
    finally:
        env.close()
        ref.close()


def test_resume_removes_a_killed_writers_temporary_files(tmp_path):
    """A SIGKILL between a temporary file's creation and its rename leaves a hidden
    ``.last.<random>.pt``; the next writer of the folder (holding its lock) removes such files
    and nothing else."""
    cfg = small_cfg("ppo", iters=2, runner={"save_interval": 1, "log_dir": str(tmp_path)})
    r = Runner(tiny_env(cfg), cfg, tmp_path / "run")
    r.learn(1)
    ck = tmp_path / "run" / "checkpoints"
    stale = [
        ck / ".last.k1l3d_x.pt",
        ck / ".ckpt_000002.ab12.pt",
        tmp_path / "run" / ".metrics.zz.csv",
    ]
    for f in stale:
        f.write_bytes(b"half a file")
    keep = ck / "notes.txt"
    keep.write_text("mine")
    resumed = Runner(tiny_env(cfg), cfg, tmp_path / "run")
    resumed.load(ck / "last.pt")
    resumed.learn()
    assert not any(f.exists() for f in stale)
    assert keep.read_text() == "mine" and (ck / "ckpt_000002.pt").is_file()


def test_a_kill_between_the_two_checkpoint_writes_leaves_last_pt_newest(tmp_path, monkeypatch):
    """save() writes last.pt before ckpt_N.pt: a process dying between the two writes (the
    second write raises here) still leaves last.pt, as new as any periodic checkpoint, so the
    `--resume .../last.pt` the CLI points at exists even after a kill at the first save."""
    import riskloco.rl.runner as runner_mod

    cfg = small_cfg("ppo", iters=1, runner={"save_interval": 1, "log_dir": str(tmp_path)})
    real = runner_mod.save_checkpoint
    calls = []

    def dies_on_the_second_write(path, payload):
        calls.append(path.name)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed between the writes")
        return real(path, payload)

    r = Runner(tiny_env(cfg), cfg, tmp_path / "run")
    r.iteration = 1
    monkeypatch.setattr(runner_mod, "save_checkpoint", dies_on_the_second_write)
    with pytest.raises(KeyboardInterrupt):
        r.save()
    ck = tmp_path / "run" / "checkpoints"
    assert calls == ["last.pt", "ckpt_000001.pt"]
    assert (ck / "last.pt").is_file() and not list(ck.glob("ckpt_*.pt"))
    assert load_checkpoint(ck / "last.pt")["iteration"] == 1

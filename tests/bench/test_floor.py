"""bench floor: its matrix products are the work the real networks do (counted by torch on
the ActorCritic itself), its bound is the formula it prints, and a peer record is read from
what `bench peer` writes."""

from __future__ import annotations

import json

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from riskloco.bench.floor import bench_floor, best_throughput, layer_dims, matmul_floor
from riskloco.rl.networks import ActorCritic


def _torch_flop(fn) -> float:
    with FlopCounterMode(display=False) as fc:
        fn()
    return float(fc.get_total_flops())


@pytest.mark.parametrize("hidden,critic_hidden", [((16, 8), None), ((16, 8), (12,))])
def test_floor_counts_the_flops_torch_does_on_the_real_networks(hidden, critic_hidden):
    N, T, n_obs, C, A, K, E, M = 8, 3, 5, 7, 2, 3, 2, 4
    fl = matmul_floor(N, T, n_obs, C, A, hidden, critic_hidden, K, E, M, repeats=1, threads=(1,))
    model = ActorCritic(n_obs, C, A, hidden, hidden if critic_hidden is None else critic_hidden,
                        critic_outputs=K)  # fmt: skip
    mb = N * T // M

    def one_minibatch():  # what the update does per minibatch: both nets, forward + backward
        obs, cobs = torch.randn(mb, n_obs), torch.randn(mb, C)
        (model.act_mean(obs).sum() + model.critic_out(cobs).sum()).backward()

    def rollout():  # T steps of actor + critic, then the bootstrap's critic pass
        with torch.no_grad():
            for _ in range(T):
                model.act_mean(torch.randn(N, n_obs))
                model.critic_out(torch.randn(N, C))
            model.critic_out(torch.randn(N, C))

    assert fl.update_gflop * 1e9 == pytest.approx(E * M * _torch_flop(one_minibatch))
    assert fl.inference_gflop * 1e9 == pytest.approx(_torch_flop(rollout))
    assert fl.update_s > 0 and fl.inference_s > 0 and fl.total_s == fl.update_s + fl.inference_s
    assert fl.update_threads == fl.inference_threads == 1


def test_layer_dims_and_bad_sizes():
    assert layer_dims(48, (128, 64), 12) == [(48, 128), (128, 64), (64, 12)]
    with pytest.raises(ValueError, match="sizes must be >= 1"):
        matmul_floor(num_envs=0)
    with pytest.raises(ValueError, match="minibatches"):
        matmul_floor(num_envs=2, num_steps=2, minibatches=5)
    with pytest.raises(ValueError, match="activation must be one of"):
        matmul_floor(num_envs=2, num_steps=2, activation="gelu")


def test_best_throughput_is_the_iteration_bound():
    # 24,576 steps at 24,576 steps/s alone = 1 s, plus 0.5 s of products: 1.5 s per iteration
    assert best_throughput(24_576, 0.5, 24_576) == pytest.approx(24_576 / 1.5)
    assert best_throughput(1000, 0.0, 10) == pytest.approx(1000)
    with pytest.raises(ValueError, match="env_alone > 0"):
        best_throughput(0, 0.1, 10)


def _peer_record(path, with_alone=True):
    def row(tp):
        r = {"train_steps_per_s": tp, "physics_steps_per_s": 2000.0}
        return r | ({"env_alone_steps_per_s": 1000.0} if with_alone else {})

    rows = [{"seed": s, "riskloco": row(600.0 + s), "rsl_rl": row(500.0 + s)} for s in (1, 2)]
    path.write_text(json.dumps({"rows": rows}))
    return str(path)


def test_bench_floor_prints_the_bound_and_the_ratio_to_a_peer(tmp_path, capsys):
    out = bench_floor(num_envs=4, alone_seconds=0.05, repeats=1,
                      peer_json=_peer_record(tmp_path / "peer.json"))  # fmt: skip
    text = capsys.readouterr().out
    assert "bound, matrix products alone" in text and "x rsl_rl" in text
    assert out["rsl_rl_share"] == pytest.approx((0.501 + 0.502) / 2)
    assert out["riskloco_share"] == pytest.approx((0.601 + 0.602) / 2)
    assert out["best_share"] == pytest.approx(
        out["best_steps_per_s"] / out["env_alone_steps_per_s"]
    )
    assert out["best_ratio"] == pytest.approx(out["best_share"] / out["rsl_rl_share"])
    # the target's budget: an iteration of env_s / (ratio * peer share) seconds in all
    assert out["budget_ratio_s"] == pytest.approx(
        out["env_s"] / (1.5 * out["rsl_rl_share"]) - out["env_s"]
    )
    assert out["budget_share_s"] == pytest.approx(out["env_s"] / 0.75 - out["env_s"])
    # the activations only add time: their bound is below the bare products'
    assert out["floor_update_act_s"] > 0 and out["floor_inference_act_s"] > 0
    assert out["best_act_steps_per_s"] < out["best_steps_per_s"]
    assert out["best_act_ratio"] == pytest.approx(out["best_act_share"] / out["rsl_rl_share"])


def test_bench_floor_refuses_a_record_without_the_env_alone(tmp_path):
    with pytest.raises(ValueError, match="env_alone_steps_per_s"):
        bench_floor(num_envs=4, alone_seconds=0.05,
                    peer_json=_peer_record(tmp_path / "p.json", with_alone=False))  # fmt: skip
    (tmp_path / "e.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="no rows"):
        bench_floor(num_envs=4, alone_seconds=0.05, peer_json=str(tmp_path / "e.json"))
    with pytest.raises(ValueError, match="--target-share"):
        bench_floor(target_share=1.5)

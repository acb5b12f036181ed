"""The learner's device (--runner.device): checked where it enters, and a CPU learner's
checkpoint holds CPU tensors only."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from riskloco.domains import DomainError
from riskloco.rl.config import RunnerConfig, TinyEnvConfig, TrainConfig
from riskloco.rl.runner import Runner, learner_device


def test_a_bad_device_name_names_the_field():
    with pytest.raises(DomainError, match="device must be cpu, cuda or cuda:N"):
        RunnerConfig(device="tpu")


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-GPU error")
def test_a_cuda_learner_without_cuda_names_the_flag():
    cfg = replace(TrainConfig(), runner=RunnerConfig(device="cuda"))
    with pytest.raises(ValueError, match="--runner.device 'cuda' asks for a CUDA GPU"):
        learner_device(cfg)


def test_overlap_with_a_cuda_learner_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    base = TrainConfig()
    cfg = replace(base, runner=RunnerConfig(device="cuda:0"), ppo=replace(base.ppo, overlap=True))
    with pytest.raises(ValueError, match="--ppo.overlap"):
        learner_device(cfg)


def test_cpu_learner_checkpoint_is_on_the_cpu():
    cfg = TrainConfig(env=TinyEnvConfig(num_envs=8), algo="ppo")
    runner = Runner(cfg.make_env(), cfg)
    assert runner.device == torch.device("cpu")
    ckpt = runner.checkpoint_dict()

    def devices(x):
        if isinstance(x, torch.Tensor):
            yield x.device.type
        elif isinstance(x, dict):
            for v in x.values():
                yield from devices(v)
        elif isinstance(x, list | tuple):
            for v in x:
                yield from devices(v)

    assert set(devices(ckpt)) == {"cpu"}

"""The engine interface (riskloco.sim.engine): choosing an engine and a device, the errors a
bad choice gives, and the torch kinematics against BatchSim's NumPy ones."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from riskloco.domains import DomainError
from riskloco.sim import BatchSim, SimConfig
from riskloco.sim.batch import foot_positions, quat_rotate_inverse
from riskloco.sim.engine import (
    Engine,
    foot_positions_t,
    make_engine,
    quat_rotate_inverse_t,
    resolve_device,
)

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-GPU error")


def test_default_engine_is_batchsim_on_the_cpu():
    sim = make_engine(SimConfig(), num_worlds=2)
    assert isinstance(sim, BatchSim) and isinstance(sim, Engine)
    assert sim.device == torch.device("cpu")


@pytest.mark.parametrize("bad", ["gpu", "cuda:x", "CPU ", "cuda:-1", ""])
def test_a_device_name_outside_the_domain_names_the_field(bad):
    with pytest.raises(DomainError, match="device must be cpu, cuda or cuda:N"):
        SimConfig(device=bad)


def test_an_unknown_backend_names_the_field():
    with pytest.raises(DomainError, match="backend"):
        SimConfig(backend="jax")


@no_cuda
@pytest.mark.parametrize("dev", ["cuda", "cuda:1"])
def test_a_cuda_device_without_cuda_names_the_flag(dev):
    with pytest.raises(ValueError, match=r"--env.sim.device .*no.*use --env.sim.device cpu"):
        resolve_device(dev)
    with pytest.raises(ValueError, match="--runner.device"):
        resolve_device(dev, "--runner.device")
    with pytest.raises(ValueError, match="--env.sim.device"):
        make_engine(SimConfig(device=dev), num_worlds=1)


def test_the_mujoco_backend_refuses_a_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match="mujoco backend runs on the CPU only"):
        make_engine(SimConfig(device="cuda"), num_worlds=1)


def test_the_warp_backend_without_its_extra_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # import fails
    with pytest.raises(
        ImportError, match=r"--env.sim.backend warp .*pip install 'riskloco\[warp\]'"
    ):
        make_engine(SimConfig(backend="warp"), num_worlds=1)


def test_torch_kinematics_match_the_numpy_ones():
    rng = np.random.default_rng(0)
    qpos = rng.normal(size=(16, 19))
    qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    want = foot_positions(qpos)
    got = foot_positions_t(torch.from_numpy(qpos)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-12)
    v = rng.normal(size=(16, 3))
    np.testing.assert_allclose(
        quat_rotate_inverse_t(torch.from_numpy(qpos[:, 3:7]), torch.from_numpy(v)).numpy(),
        quat_rotate_inverse(qpos[:, 3:7], v),
        atol=1e-12,
    )

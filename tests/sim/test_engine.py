"""The engine interface (riskloco.sim.engine): choosing an engine and a device, the errors a
bad choice gives; the one SimFrame formula every engine uses, and the NumPy rotations against
the rotation matrix."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from riskloco.domains import DomainError
from riskloco.robots import go2
from riskloco.sim import BatchSim, SimConfig
from riskloco.sim.batch import frame_from_state, quat_rotate, quat_rotate_inverse
from riskloco.sim.engine import Engine, make_engine, resolve_device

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


def _rotation(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of one unit quaternion (w, x, y, z), written out."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def test_the_numpy_rotations_are_the_rotation_matrix_and_broadcast():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(16, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(16, 3))
    want = np.stack([_rotation(qi) @ vi for qi, vi in zip(q, v, strict=True)])
    np.testing.assert_allclose(quat_rotate(q, v), want, atol=1e-12)
    np.testing.assert_allclose(quat_rotate_inverse(q, want), v, atol=1e-12)
    # one quaternion for many vectors, and many quaternions for one vector
    np.testing.assert_allclose(quat_rotate(q[:1], v), v @ _rotation(q[0]).T, atol=1e-12)
    np.testing.assert_allclose(
        quat_rotate_inverse(q, v[0]), [_rotation(qi).T @ v[0] for qi in q], atol=1e-12
    )


def _state(n: int = 4) -> dict:
    qpos = torch.zeros(n, 19, dtype=torch.float64)
    qpos[:, 2], qpos[:, 3] = 0.3, 1.0
    return dict(
        qpos=qpos,
        qvel=torch.zeros(n, 18, dtype=torch.float64),
        torque=torch.ones(n, 12, dtype=torch.float64),
        torque_sq=torch.ones(n, 12, dtype=torch.float64),
        contact=torch.ones(n, 5, dtype=torch.bool),
        contact_valid=torch.ones(n, dtype=torch.bool),
        flagged=torch.zeros(n, dtype=torch.bool),
        robot=go2.SPEC,
    )


def test_the_frame_of_a_state_flags_divergence_and_masks_stale_contacts():
    s = _state()
    s["qpos"][0, 5] = float("nan")  # world 0: not finite
    s["qvel"][1, 7] = 2e3  # world 1: faster than MAX_ABS_QVEL
    s["flagged"][2] = True  # world 2: the engine's own report
    s["contact_valid"][3] = False  # world 3: reset since its step
    s["qpos"][3, 3:7] = torch.tensor([2.0, 0.0, 0.0, 0.0])  # not unit
    f = frame_from_state(**s)
    assert f.diverged.tolist() == [True, True, True, False]
    assert f.foot_contact.tolist() == [[True] * 4] * 3 + [[False] * 4]
    assert f.base_contact.tolist() == [True, True, True, False]
    assert f.base_quat_w.dtype == torch.float32 and f.foot_pos_w.shape == (4, 4, 3)
    np.testing.assert_allclose(f.base_quat_w[3], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(f.projected_gravity_b[3], [0.0, 0.0, -1.0])
    assert torch.isfinite(f.foot_pos_w).all()  # a NaN state gives finite feet, flagged above


def test_the_frame_holds_copies_not_views_of_the_engine_buffers():
    s = _state(2)
    for buf in ("qpos", "qvel", "torque", "torque_sq"):
        s[buf] = s[buf].float()  # float32 in, float32 out: no cast that would copy
    f = frame_from_state(**s)
    for buf in ("qpos", "qvel", "torque", "torque_sq"):
        s[buf].add_(5.0)
    s["contact"].zero_()
    assert f.base_pos_w[0].tolist() == pytest.approx([0.0, 0.0, 0.3])
    assert f.joint_vel.abs().max() == 0 and (f.joint_torque == 1).all()
    assert (f.joint_torque_sq == 1).all() and f.foot_contact.all()

"""ONNX export of a checkpoint's deterministic policy (normaliser included), checked against
onnxruntime before it is written.

The checkpoint is checked first (:func:`riskloco.rl.checkpoint.load_checkpoint`: finite weights
and normaliser, the shapes). The model is exported into memory, compared with the PyTorch policy
on random inputs (:func:`onnx_matches`: ``allclose``, which a NaN fails), and only then written
(:func:`riskloco.io.atomic_write_bytes`): a failed check or a failed write (a full disk, a file-
size limit) leaves the previous ``.onnx`` as it was.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import torch

from riskloco.io import atomic_write_bytes
from riskloco.rl.checkpoint import Policy

__all__ = ["export_onnx", "check_onnx", "onnx_matches", "ONNX_ATOL"]

#: the largest difference between ONNX and PyTorch actions an export accepts
ONNX_ATOL = 1e-4


class _Wrapped(torch.nn.Module):
    """The Policy's forward without its no_grad context (traceable)."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.actor, self.obs_norm = policy.actor, policy.obs_norm

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.obs_norm(obs))


class _Conditioned(torch.nn.Module):
    """An alpha-conditioned policy with the risk level as a second input:
    ``forward(obs[N, O], alpha[N, 1]) -> actions[N, A]`` (the feature log(alpha / floor) /
    log(1 / floor) computed inside, as :func:`riskloco.rl.networks.alpha_feature`)."""

    def __init__(self, policy: Policy, floor: float):
        super().__init__()
        self.actor, self.obs_norm, self.floor = policy.actor, policy.obs_norm, float(floor)
        self.env_spec = policy.env_spec

    def forward(self, obs: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        f = torch.log(alpha / self.floor) / float(np.log(1.0 / self.floor))
        return self.actor(self.obs_norm(torch.cat([obs, f], -1)))


def _outputs(
    policy: Policy | _Conditioned,
    model: str | Path | bytes,
    num_samples: int,
    seed: int,
    num_obs: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(onnxruntime's, PyTorch's) actions on random observations ([num_samples, O], N(0,
    2^2)) and, for a conditioned policy, random risk levels (log-uniform on [0.05, 1]);
    ``model`` is an .onnx file or its bytes."""
    import onnxruntime as ort

    g = torch.Generator().manual_seed(seed)
    n_obs = num_obs if num_obs is not None else policy.env_spec["num_obs"]
    obs = 2.0 * torch.randn(num_samples, n_obs, generator=g)
    src = model if isinstance(model, bytes) else str(model)
    sess = ort.InferenceSession(src, providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    if isinstance(policy, _Conditioned):
        alpha = torch.exp(np.log(0.05) * torch.rand(num_samples, 1, generator=g))
        with torch.no_grad():
            ref = policy(obs, alpha).numpy()
        out = sess.run(None, {names[0]: obs.numpy(), names[1]: alpha.numpy()})[0]
        return out, ref
    ref = policy(obs).numpy()
    out = sess.run(None, {names[0]: obs.numpy()})[0]
    return out, ref


def check_onnx(
    policy: Policy, onnx_path: str | Path | bytes, num_samples: int = 256, seed: int = 0
) -> float:
    """Max |torch - onnxruntime| over random observations ([num_samples, O], N(0, 2^2));
    NaN when either side gives a non-finite action."""
    out, ref = _outputs(policy, onnx_path, num_samples, seed)
    if out.shape != ref.shape or not (np.isfinite(out).all() and np.isfinite(ref).all()):
        return float("nan")
    return float(np.max(np.abs(out - ref)))


def onnx_matches(
    policy: Policy,
    model: str | Path | bytes,
    atol: float = ONNX_ATOL,
    num_samples: int = 256,
    seed: int = 0,
) -> bool:
    """Whether the ONNX model gives the policy's actions on random observations: same shape
    and ``numpy.allclose(onnx, torch, rtol=0, atol=atol)``, which is False on any NaN."""
    out, ref = _outputs(policy, model, num_samples, seed)
    return out.shape == ref.shape and bool(np.allclose(out, ref, rtol=0.0, atol=atol))


def export_onnx(
    checkpoint: str | Path, out_path: str | Path, opset: int = 17, verbose: bool = True
) -> Path:
    """Export the checkpoint's policy (input ``obs[N, O]`` float32, output ``actions[N, A]``,
    dynamic N), compare it with the PyTorch policy on random inputs (printing the max abs
    difference) and write ``out_path`` atomically only when they agree.

    Returns the path; raises RuntimeError (nothing written) when the outputs are not
    ``allclose`` within :data:`ONNX_ATOL` (a NaN fails), :class:`riskloco.io.WriteError` when
    the file cannot be written (the previous one is left as it was).
    """
    from riskloco.rl.checkpoint import (
        alpha_conditioned,
        load_checkpoint,
        policy_from_checkpoint,
        split_alpha_spec,
    )

    path, alpha = split_alpha_spec(checkpoint)
    ckpt = load_checkpoint(path)
    out_path = Path(out_path)
    n_obs = ckpt["env_spec"]["num_obs"]
    names = ["obs"]
    axes = {"obs": {0: "batch"}, "actions": {0: "batch"}}
    if alpha_conditioned(ckpt):
        if alpha is not None:
            raise ValueError(
                f"{checkpoint}: the ONNX model of an alpha-conditioned policy takes alpha as an "
                f"input (obs[N, {n_obs}], alpha[N, 1]); export {path} without @ALPHA"
            )
        policy = policy_from_checkpoint(ckpt, 1.0, str(path))
        module: torch.nn.Module = _Conditioned(policy, ckpt["algo_state"].get("alpha_min", 0.05))
        dummy: tuple = (torch.zeros(1, n_obs), torch.ones(1, 1))
        names.append("alpha")
        axes["alpha"] = {0: "batch"}
        ref: Policy | _Conditioned = module  # type: ignore[assignment]
    else:
        policy = policy_from_checkpoint(ckpt, alpha, str(path))
        module = _Wrapped(policy)
        dummy = (torch.zeros(1, n_obs),)
        ref = policy
    module.eval()
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", DeprecationWarning
        )  # the TorchScript exporter (no onnxscript)
        torch.onnx.export(
            module,
            dummy,
            buf,
            input_names=names,
            output_names=["actions"],
            dynamic_axes=axes,
            opset_version=opset,
            dynamo=False,
        )
    data = buf.getvalue()
    diff = check_onnx(ref, data)  # type: ignore[arg-type]
    if not onnx_matches(ref, data):  # type: ignore[arg-type]
        raise RuntimeError(
            f"ONNX export of {checkpoint} does not reproduce the policy (max abs difference "
            f"{diff:.3g}, allowed {ONNX_ATOL:g}); {out_path} not written"
        )
    atomic_write_bytes(out_path, data)
    if verbose:
        print(
            f"exported {out_path} ({policy.name}, algo={policy.algo}, "
            + ("alpha: an input" if len(names) == 2 else f"alpha={policy.alpha}")
            + f"); max abs diff vs torch on random inputs: {diff:.3g}"
        )
    return out_path

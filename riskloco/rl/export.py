"""ONNX export of a checkpoint's deterministic policy (normaliser included), checked against
onnxruntime."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from riskloco.rl.checkpoint import Policy, load_policy

__all__ = ["export_onnx", "check_onnx"]


class _Wrapped(torch.nn.Module):
    """The Policy's forward without its no_grad context (traceable)."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.actor, self.obs_norm = policy.actor, policy.obs_norm

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.obs_norm(obs))


def check_onnx(
    policy: Policy, onnx_path: str | Path, num_samples: int = 256, seed: int = 0
) -> float:
    """Max |torch - onnxruntime| over random observations ([num_samples, O], N(0, 2^2))."""
    import onnxruntime as ort

    g = torch.Generator().manual_seed(seed)
    obs = 2.0 * torch.randn(num_samples, policy.env_spec["num_obs"], generator=g)
    ref = policy(obs).numpy()
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    out = sess.run(None, {sess.get_inputs()[0].name: obs.numpy()})[0]
    return float(np.max(np.abs(out - ref)))


def export_onnx(
    checkpoint: str | Path, out_path: str | Path, opset: int = 17, verbose: bool = True
) -> Path:
    """Write ``out_path`` (input ``obs[N, O]`` float32, output ``actions[N, A]``, dynamic N),
    then compare with the PyTorch policy on random inputs and print the max abs difference.

    Returns the path; raises RuntimeError if the difference exceeds 1e-4.
    """
    policy = load_policy(checkpoint)
    module = _Wrapped(policy).eval()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, policy.env_spec["num_obs"])
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", DeprecationWarning
        )  # the TorchScript exporter (no onnxscript)
        torch.onnx.export(
            module,
            (dummy,),
            str(out_path),
            input_names=["obs"],
            output_names=["actions"],
            dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
            opset_version=opset,
            dynamo=False,
        )
    diff = check_onnx(policy, out_path)
    if verbose:
        print(
            f"exported {out_path} ({policy.name}, algo={policy.algo}, alpha={policy.alpha}); "
            f"max abs diff vs torch on random inputs: {diff:.3g}"
        )
    if diff > 1e-4:
        raise RuntimeError(f"ONNX output differs from torch by {diff}")
    return out_path

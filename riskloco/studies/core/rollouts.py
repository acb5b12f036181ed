"""Rollouts of a policy in a batched env: the returns of the episodes that end
(docs/CONTRACTS.md's ``info["episode"]``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.rl.checkpoint import feed_rewards, reset_rewards

__all__ = ["ended_returns", "rollout_returns"]


def ended_returns(info: dict, done: torch.Tensor) -> torch.Tensor:
    """``[N]`` float64: the return of the episode each world ended this step, read from
    ``info["episode"]`` (which lists the ended worlds in world order; its ``world`` entry is
    used when the env gives one), NaN where no episode ended.

    Raises:
        RuntimeError: the env ended episodes without reporting them in ``info["episode"]``.
    """
    done = torch.as_tensor(done).reshape(-1)
    out = torch.full(done.shape, float("nan"), dtype=torch.float64)
    if not bool(done.any()):
        return out
    ids = torch.nonzero(done).squeeze(1)
    ep = info.get("episode")
    ret = None if ep is None else ep.get("return")
    if ret is None or torch.as_tensor(ret).numel() != ids.numel():
        raise RuntimeError(
            f"the env ended {ids.numel()} episode(s) without reporting them in "
            "info['episode'] (return, length), as docs/CONTRACTS.md requires"
        )
    if "world" in ep:
        ids = torch.as_tensor(ep["world"]).reshape(-1).long()
    out[ids] = torch.as_tensor(ret).double().reshape(-1)
    return out


@torch.no_grad()
def rollout_returns(
    policy: Callable[[torch.Tensor], Any],
    env,
    num_steps: int,
    on_step: Callable[[int], None] | None = None,
    first_only: bool = False,
) -> pd.DataFrame:
    """Run ``policy`` for ``num_steps`` control steps in a batched ``env``; one row per
    ended episode: ``world``, ``return`` (undiscounted), ``length`` (control steps),
    ``terminated`` (True: a fall; False: a time-out). ``first_only``: only each world's
    first ended episode (the protocol ``long``); the rollout stops once every world has
    ended one.

    The episode statistics are the env's own, read from ``info["episode"]`` (the batched-env
    contract, docs/CONTRACTS.md): the env emits the ended episodes in world order, so their
    worlds are those where ``terminated | truncated``; ``info["episode"]["terminated"]`` is
    used when the env provides it. Episodes still running at the end are dropped (they are
    incomplete). ``on_step(n)`` is called after each step with the worlds stepped (progress).

    Raises:
        RuntimeError: the env ended episodes without reporting them in ``info["episode"]``.
    """
    obs, _, _ = env.reset()
    n = env.num_envs
    reset_rewards(policy)
    rows_world, rows_ret, rows_len, rows_term = [], [], [], []
    seen = torch.zeros(n, dtype=torch.bool)  # first_only: worlds that have ended an episode
    for _ in range(num_steps):
        act = torch.as_tensor(policy(obs))
        obs, _, rew, term, trunc, info = env.step(act)
        term = torch.as_tensor(term).reshape(n)
        done = term | torch.as_tensor(trunc).reshape(n)
        feed_rewards(policy, rew, done)
        if bool(done.any()):
            ids = torch.nonzero(done).squeeze(1)
            ep = info.get("episode")
            if ep is None or "return" not in ep or "length" not in ep:
                raise RuntimeError(
                    f"{type(env).__name__} ended {ids.numel()} episode(s) without reporting "
                    "them in info['episode'] (return, length), as docs/CONTRACTS.md requires"
                )
            ret = torch.as_tensor(ep["return"]).reshape(-1)
            if ret.numel() != ids.numel():
                raise RuntimeError(
                    f"{type(env).__name__} reported {ret.numel()} ended episode(s) in "
                    f"info['episode'] but {ids.numel()} world(s) are terminated | truncated"
                )
            if "world" in ep:
                ids = torch.as_tensor(ep["world"]).reshape(-1).long()
            ended_term = ep.get("terminated", term[ids])
            rows_world.append(ids.numpy().copy())
            rows_ret.append(ret.double().numpy().copy())
            rows_len.append(torch.as_tensor(ep["length"]).reshape(-1).long().numpy().copy())
            rows_term.append(torch.as_tensor(ended_term).reshape(-1).bool().numpy().copy())
            if first_only:
                seen[ids] = True
        if on_step is not None:
            on_step(n)
        if first_only and bool(seen.all()):
            break
    if not rows_world:
        return pd.DataFrame(
            {
                "world": pd.Series(dtype=np.int64),
                "return": pd.Series(dtype=np.float64),
                "length": pd.Series(dtype=np.int64),
                "terminated": pd.Series(dtype=bool),
            }
        )
    out = pd.DataFrame(
        {
            "world": np.concatenate(rows_world).astype(np.int64),
            "return": np.concatenate(rows_ret),
            "length": np.concatenate(rows_len).astype(np.int64),
            "terminated": np.concatenate(rows_term).astype(bool),
        }
    )
    if first_only:  # rows are in time order: a world's first row is its first episode
        out = out.drop_duplicates("world", keep="first").reset_index(drop=True)
    return out

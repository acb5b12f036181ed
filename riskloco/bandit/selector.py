"""Online policy selection on a batched env: M worlds, one bandit each, blocks of T steps.

Every world runs the policy (arm) its own bandit chose for ``block_steps`` control steps,
sums the rewards of those steps (undiscounted; episodes may end and auto-reset inside the
block, the sum still runs over all T steps), and feeds that block return to its bandit.
All worlds switch in lock-step, so one batched ``select`` / ``update`` serves all M worlds
per block, and each policy is evaluated only on the worlds that chose it.

The env follows ``docs/CONTRACTS.md`` (``num_envs``, ``reset(seed) -> (obs, critic_obs,
info)``, ``step(actions) -> (obs, critic_obs, reward, terminated, truncated, info)``); a
policy is a callable ``obs[n, O] -> actions[n, A]`` (e.g. ``riskloco.rl.checkpoint.
load_policy(path)``). torch tensors and numpy arrays both work.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from numbers import Integral
from typing import Any

import numpy as np
import pandas as pd

from riskloco.bandit.batched import BatchedBandit, make_batched

__all__ = [
    "BlockSchedule",
    "check_block_steps",
    "OnlineSelector",
    "run_selection",
    "HISTORY_COLUMNS",
]

#: columns of the DataFrame returned by the selector (and by offline replay, with ``trial``
#: in place of ``world``)
HISTORY_COLUMNS = ("world", "block", "step", "arm", "policy", "return", "episodes_ended")


def _to_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _policy_name(policy: Any, k: int) -> str:
    name = getattr(policy, "name", None)
    return str(name) if name else f"arm{k}"


def check_block_steps(block_steps: Any) -> int:
    """``block_steps`` (T, control steps per block) as an int; ValueError unless an integer
    >= 1."""
    if isinstance(block_steps, bool) or not isinstance(block_steps, Integral) or block_steps < 1:
        raise ValueError(f"block_steps (T) must be an integer >= 1, got {block_steps!r}")
    return int(block_steps)


class BlockSchedule:
    """Algorithm 2's block bookkeeping, one control step at a time: :meth:`start` asks the
    bandit for the block's arms, :meth:`add` sums each step's reward, and the T-th step's
    :meth:`add` feeds the block's return to the bandit. :class:`OnlineSelector` (M worlds, a
    ``BatchedBandit``, ``[M]`` arms and rewards) and ``riskloco deploy`` (one robot, a scalar
    ``Bandit``, an int arm and float rewards) both run their blocks with it.

    Attributes: ``arms`` (the bandit's choice for the block in progress), ``ret`` (the sum of
    its rewards so far), ``steps`` (its steps so far).
    """

    def __init__(self, bandit: Any, block_steps: int) -> None:
        self.bandit = bandit
        self.block_steps = check_block_steps(block_steps)
        self.arms: Any = None
        self.ret: Any = 0.0
        self.steps = 0

    def start(self) -> Any:
        """A new block: the bandit's arms for it (its return and step count start at 0)."""
        self.arms = self.bandit.select()
        self.ret, self.steps = 0.0, 0
        return self.arms

    def add(self, reward: Any) -> bool:
        """One step's reward; True when it completes the block (the bandit was updated with
        the block's return, ``ret``)."""
        self.ret = self.ret + reward
        self.steps += 1
        if self.steps < self.block_steps:
            return False
        self.bandit.update(self.arms, self.ret)
        return True


class OnlineSelector:
    """Run K policies on a batched env with one bandit per world.

    Args:
        env: batched env (M = ``env.num_envs`` worlds).
        policies: K callables ``obs[n, O] -> actions[n, A]``.
        bandit: a name from ``riskloco.bandit.NAMES`` or a ``BatchedBandit`` with
            ``n_worlds == M`` and ``n_arms == K``.
        block_steps: T >= 1, control steps per pull (the paper's episode length).
        policy_names: K labels for the ``policy`` column (default: ``policy.name`` or
            ``arm{k}``).
        seed: passed to ``env.reset`` on the first ``run``.
        **bandit_params: parameters of the named bandit (e.g. ``confidence``).

    ``run(n_blocks)`` may be called repeatedly; it continues where the last call stopped.
    """

    def __init__(
        self,
        env: Any,
        policies: Sequence[Callable[[Any], Any]],
        bandit: str | BatchedBandit = "eb-ucb",
        *,
        block_steps: int,
        policy_names: Sequence[str] | None = None,
        seed: int | None = None,
        **bandit_params: Any,
    ) -> None:
        check_block_steps(block_steps)
        self.policies = list(policies)
        if not self.policies:
            raise ValueError("need at least one policy (K >= 1)")
        if not all(callable(p) for p in self.policies):
            raise ValueError("every policy must be callable obs[n, O] -> actions[n, A]")
        self.env = env
        self.n_worlds = int(env.num_envs)
        self.block_steps = int(block_steps)
        k = len(self.policies)
        if isinstance(bandit, BatchedBandit):
            if bandit_params:
                raise ValueError("bandit_params only apply when the bandit is given by name")
            if bandit.n_worlds != self.n_worlds or bandit.n_arms != k:
                raise ValueError(
                    f"bandit has M={bandit.n_worlds}, K={bandit.n_arms}; "
                    f"env has M={self.n_worlds} worlds and there are K={k} policies"
                )
            self.bandit = bandit
        else:
            self.bandit = make_batched(bandit, k, self.n_worlds, **bandit_params)
        if policy_names is None:
            policy_names = [_policy_name(p, i) for i, p in enumerate(self.policies)]
        if len(policy_names) != k:
            raise ValueError(f"{len(policy_names)} policy names for {k} policies")
        self.policy_names = [str(n) for n in policy_names]
        self.seed = seed
        self._obs: Any = None
        self._blocks_done = 0
        self._records: list[dict[str, np.ndarray]] = []

    @property
    def blocks_done(self) -> int:
        return self._blocks_done

    @property
    def steps_done(self) -> int:
        """Control steps run so far (per world)."""
        return self._blocks_done * self.block_steps

    def _act(self, obs: Any, groups: list[tuple[int, Any]]) -> Any:
        """Actions ``[M, A]``: policy k evaluated only on the worlds in its group."""
        if len(groups) == 1:
            return self.policies[groups[0][0]](obs)
        actions = None
        for k, idx in groups:
            pol = self.policies[k]
            if getattr(pol, "needs_rewards", False):  # capped PPO: its worlds' running returns
                a_k = pol(obs[idx], rows=idx)
            else:
                a_k = pol(obs[idx])
            if actions is None:
                if hasattr(a_k, "new_empty"):
                    actions = a_k.new_empty((self.n_worlds, *a_k.shape[1:]))
                else:
                    a_k = np.asarray(a_k)
                    actions = np.empty((self.n_worlds, *a_k.shape[1:]), dtype=a_k.dtype)
            actions[idx] = a_k
        return actions

    def _groups(self, obs: Any, arms: np.ndarray) -> list[tuple[int, Any]]:
        groups = []
        for k in np.unique(arms):
            idx = np.flatnonzero(arms == k)
            if hasattr(obs, "device"):  # torch: index with a LongTensor on obs' device
                import torch

                idx = torch.as_tensor(idx, dtype=torch.long, device=obs.device)
            groups.append((int(k), idx))
        return groups

    def run(self, n_blocks: int, *, progress: bool = False) -> pd.DataFrame:
        """Run ``n_blocks`` more blocks in every world; return all blocks so far.

        Returns:
            DataFrame with one row per (world, block): ``world``, ``block`` (0-based),
            ``step`` (control steps elapsed at the block's end, ``(block + 1) * T``),
            ``arm``, ``policy``, ``return`` (sum of the T rewards), ``episodes_ended``
            (terminations + time-outs inside the block).
        """
        from riskloco.rl.checkpoint import feed_rewards, reset_rewards  # torch: on use only

        if isinstance(n_blocks, bool) or not isinstance(n_blocks, Integral) or n_blocks < 1:
            raise ValueError(f"n_blocks must be an integer >= 1, got {n_blocks!r}")
        if self._obs is None:
            self._obs = self.env.reset(seed=self.seed)[0]
            for p in self.policies:  # capped PPO's running returns start again
                reset_rewards(p)
        grad_ctx = _no_grad()
        iterator: Any = range(n_blocks)
        if progress:
            try:
                from tqdm.auto import tqdm

                iterator = tqdm(iterator, desc="bandit blocks")
            except ImportError:  # pragma: no cover
                pass
        worlds = np.arange(self.n_worlds)
        blocks = BlockSchedule(self.bandit, self.block_steps)
        with grad_ctx:
            for _ in iterator:
                arms = blocks.start()
                groups = self._groups(self._obs, arms)
                ended = np.zeros(self.n_worlds, dtype=np.int64)
                obs = self._obs
                for _t in range(self.block_steps):
                    actions = self._act(obs, groups)
                    obs, _critic, reward, terminated, truncated, _info = self.env.step(actions)
                    for p in self.policies:  # each world's running return (capped PPO)
                        feed_rewards(p, reward, terminated | truncated)
                    blocks.add(_to_numpy(reward).astype(np.float64).reshape(self.n_worlds))
                    ended += (_to_numpy(terminated) | _to_numpy(truncated)).reshape(self.n_worlds)
                self._obs = obs
                ret = blocks.ret
                self._blocks_done += 1
                self._records.append(
                    {
                        "world": worlds,
                        "block": np.full(self.n_worlds, self._blocks_done - 1),
                        "step": np.full(self.n_worlds, self.steps_done),
                        "arm": arms,
                        "return": ret,
                        "episodes_ended": ended,
                    }
                )
        return self.history()

    def history(self) -> pd.DataFrame:
        """All blocks run so far (see ``run``)."""
        if not self._records:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in HISTORY_COLUMNS})
        cols = {k: np.concatenate([r[k] for r in self._records]) for k in self._records[0]}
        df = pd.DataFrame(cols)
        df.insert(4, "policy", np.asarray(self.policy_names, dtype=object)[df["arm"].to_numpy()])
        return df.loc[:, list(HISTORY_COLUMNS)]


class _no_grad:
    """``torch.no_grad()`` if torch is importable, else a no-op."""

    def __enter__(self) -> None:
        try:
            import torch
        except ImportError:  # pragma: no cover
            self._ctx = None
            return
        self._ctx = torch.no_grad()
        self._ctx.__enter__()

    def __exit__(self, *exc: Any) -> None:
        if self._ctx is not None:
            self._ctx.__exit__(*exc)


def run_selection(
    env: Any,
    policies: Sequence[Callable[[Any], Any]],
    *,
    block_steps: int,
    n_blocks: int,
    bandit: str | BatchedBandit = "eb-ucb",
    policy_names: Sequence[str] | None = None,
    seed: int | None = None,
    **bandit_params: Any,
) -> pd.DataFrame:
    """One-shot ``OnlineSelector(...).run(n_blocks)``; see :class:`OnlineSelector`."""
    sel = OnlineSelector(
        env,
        policies,
        bandit,
        block_steps=block_steps,
        policy_names=policy_names,
        seed=seed,
        **bandit_params,
    )
    return sel.run(n_blocks)

"""Batched arm-selection policies: M independent bandits over the same K arms.

Every statistic is an array with a leading world axis, ``[M, K]`` (or ``[M]``), and every
``select`` / ``update`` is one vectorised numpy call for all M worlds. World ``m``'s choices
depend only on world ``m``'s data, so a batch of M worlds behaves exactly like M separate
bandits (the scalar classes in :mod:`riskloco.bandit.scalar` are this code with M = 1).

Rules shared by every algorithm here (see ``docs/bandits.md``):

* warm-up: an arm with no pull has index ``+inf``, so each arm is pulled once first, in arm
  order (``argmax`` returns the first maximum), or, with ``warmup="random"``, in an order
  drawn per world from ``warmup_seed`` (so the block after a reset does not always go to the
  same arm); warm-up pulls count in ``N_k`` and in the episode index ``e``;
* ties are broken towards the lowest arm index (deterministic, reproducible);
* the episode index of the pull being chosen is ``e = (pulls so far) + 1``;
* reward range ``R``: the ``reward_range`` given, else the range of every return observed so
  far in that world, ``max - min``, floored at ``range_floor``;
* while ``N_k = 1`` the sample variance is undefined and ``R**2 / 4`` is used (Popoviciu: the
  largest variance a variable with range ``R`` can have).

The index formulas are pure functions (``eb_ucb_index``, ``ucb1_index``, ``dkw_epsilon``,
``optimistic_cvar``, in :mod:`riskloco.bandit.indices`) so they can be read and tested on
their own. The code is cut by family, every name re-exported here: the shared state
(:mod:`riskloco.bandit.base`), the UCB-type rules (:mod:`riskloco.bandit.ucb`), Thompson
sampling (:mod:`riskloco.bandit.thompson`), the sliding window
(:mod:`riskloco.bandit.window`) and CVaR-UCB (:mod:`riskloco.bandit.cvar`); this module
holds the registry and the factory.
"""

from __future__ import annotations

import inspect
from typing import Any

from riskloco.bandit.base import WARMUP_ORDERS, BatchedBandit
from riskloco.bandit.cvar import BatchedCVaRUCB
from riskloco.bandit.indices import dkw_epsilon, eb_ucb_index, optimistic_cvar, ucb1_index
from riskloco.bandit.thompson import BatchedThompson
from riskloco.bandit.ucb import BatchedEBUCB, BatchedUCB1
from riskloco.bandit.window import BatchedSlidingWindowEBUCB

__all__ = [
    "BATCHED",
    "WARMUP_ORDERS",
    "BatchedBandit",
    "BatchedCVaRUCB",
    "BatchedEBUCB",
    "BatchedSlidingWindowEBUCB",
    "BatchedThompson",
    "BatchedUCB1",
    "NAMES",
    "dkw_epsilon",
    "eb_ucb_index",
    "make_batched",
    "optimistic_cvar",
    "ucb1_index",
]


# --------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------

BATCHED: dict[str, type[BatchedBandit]] = {
    cls.name: cls
    for cls in (
        BatchedEBUCB,
        BatchedUCB1,
        BatchedThompson,
        BatchedSlidingWindowEBUCB,
        BatchedCVaRUCB,
    )
}
NAMES: tuple[str, ...] = tuple(BATCHED)


def accepted_params(cls: type[BatchedBandit]) -> list[str]:
    """The keyword parameters ``cls`` takes: its own, then the shared ones of
    :class:`BatchedBandit` (``reward_range``, ``range_floor``, ``warmup``, ``warmup_seed``)."""
    out: list[str] = []
    for c in (cls, BatchedBandit):
        for p in inspect.signature(c.__init__).parameters.values():
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in out:
                out.append(p.name)
    return out


def _resolve(name: str, params: dict[str, Any]) -> tuple[type[BatchedBandit], dict[str, Any]]:
    if name not in BATCHED:
        raise ValueError(f"unknown bandit {name!r}; valid names: {', '.join(NAMES)}")
    params = dict(params)
    if "delta" in params:  # the paper's name for the bandit confidence
        if "confidence" in params:
            raise ValueError("give either confidence or delta, not both")
        params["confidence"] = params.pop("delta")
    cls = BATCHED[name]
    accepted = accepted_params(cls)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise TypeError(
            f"{name} takes no parameter(s) {', '.join(unknown)}; it takes: {', '.join(accepted)}"
        )
    return cls, params


def make_batched(name: str, n_arms: int, n_worlds: int = 1, **params: Any) -> BatchedBandit:
    """Build a batched bandit by name (one of ``NAMES``); ``delta`` is an alias of
    ``confidence``. Unknown names or parameters raise ``ValueError``/``TypeError``."""
    cls, params = _resolve(name, params)
    return cls(n_arms, n_worlds, **params)

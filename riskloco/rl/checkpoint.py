"""The one checkpoint format (``riskloco-ckpt-v1``, docs/CONTRACTS.md) and ``load_policy``.

Keys: ``format``, ``model``, ``optimizer``, ``obs_normalizer``, ``value_normalizer``, ``algo``,
``algo_state``, ``iteration``, ``env_steps``, ``rng`` (torch, numpy, python), ``config``,
``env_spec``; and, beyond the contract's list, ``critic_obs_normalizer``, ``learning_rate``,
``env_state`` (``env.state_dict()`` when the env has one), ``runner_state`` (last observations,
per-env running statistics: used for an exact resume) and ``name``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from riskloco.io import atomic_torch_save
from riskloco.rl.config import TrainConfig, config_from_dict
from riskloco.rl.networks import FiLMMLP, RunningNorm, alpha_feature, mlp
from riskloco.rl.risk import ALPHA

FORMAT = "riskloco-ckpt-v1"

__all__ = [
    "alpha_conditioned",
    "expand_alpha_specs",
    "levels_by_file",
    "split_alpha_spec",
    "FORMAT",
    "save_checkpoint",
    "load_checkpoint",
    "validate_checkpoint",
    "check_checkpoint_env",
    "check_policy_fits",
    "check_resumable",
    "CheckpointError",
    "rng_state",
    "set_rng_state",
    "Policy",
    "load_policy",
    "policy_from_checkpoint",
    "build_checkpoint",
    "restore_algorithm",
    "obs_extra_of",
    "feed_rewards",
    "reset_rewards",
]


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """torch.save through :func:`riskloco.io.atomic_torch_save`: a temporary file in the same
    folder, fsync'd, the umask's mode, os.replace, the folder fsync'd."""
    return atomic_torch_save(payload, path)


class CheckpointError(ValueError):
    """A checkpoint file cannot be used: missing, empty, corrupt, not riskloco's format, refused
    because loading it would run code, or trained for another env. The message names the file."""


def _safe_globals() -> list[Any]:
    """The only non-tensor types a riskloco checkpoint may hold: numpy arrays and dtypes (the
    numpy RNG state). Everything else (a class, a function, a ``__reduce__`` payload) is
    refused by ``torch.load(weights_only=True)``."""
    try:
        from numpy._core.multiarray import _reconstruct
    except ImportError:  # numpy < 2
        from numpy.core.multiarray import _reconstruct  # type: ignore[no-redef]
    out: list[Any] = [_reconstruct, np.ndarray, np.dtype]
    dtypes = getattr(np, "dtypes", None)
    if dtypes is not None:
        out += [
            getattr(dtypes, n)
            for n in ("UInt32DType", "Int64DType", "Float64DType", "Float32DType", "BoolDType")
            if hasattr(dtypes, n)
        ]
    return out


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint as data only (``torch.load(weights_only=True)``, numpy arrays
    allow-listed) and check it (:func:`validate_checkpoint`). Raises :class:`CheckpointError`
    naming the file for a missing, empty, corrupt, foreign or code-carrying file."""
    import pickle

    from riskloco.io import PathError, check_input_file

    p = Path(path)
    try:
        check_input_file(p, "checkpoint")
    except PathError as e:
        raise CheckpointError(str(e)) from None
    try:
        with torch.serialization.safe_globals(_safe_globals()):
            ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        msg = str(e)
        if "GLOBAL" in msg:
            which = msg.split("GLOBAL", 1)[1].split()[0]
            raise CheckpointError(
                f"checkpoint {p} refused: loading it would call {which}, which is not data "
                "(riskloco checkpoints hold only tensors, numbers, strings and numpy arrays; a "
                "file that asks for more could run code). Nothing from it was run."
            ) from None
        raise CheckpointError(
            f"checkpoint {p} is corrupt or not a torch checkpoint (unreadable pickle data)"
        ) from None
    except Exception as e:  # noqa: BLE001 - damaged bytes make the unpickler raise anything
        # (IndexError, TypeError, struct.error, ... seen on random bytes): all mean "not a
        # readable checkpoint", and bad input must be named, not a traceback
        detail = str(e).splitlines()[0][:200] if str(e) else "no detail"
        raise CheckpointError(
            f"checkpoint {p} is corrupt, truncated or not a torch checkpoint "
            f"({type(e).__name__}: {detail})"
        ) from None
    validate_checkpoint(ckpt, p)
    return ckpt


_REQUIRED = {
    "model": dict,
    "algo": str,
    "config": dict,
    "env_spec": dict,
    "iteration": int,
    "env_steps": int,
}


def validate_checkpoint(ckpt: Any, path: str | Path = "<checkpoint>") -> None:
    """Check a loaded checkpoint before anything uses it: the format tag, the keys and their
    types, counters that are not negative, a config that parses and validates, actor weights
    that fit the network that config and the env spec describe, every weight and normaliser
    statistic finite, and the observation normaliser present (with the env's size) when the
    config says the policy was trained with one. Raises :class:`CheckpointError` naming
    ``path`` and the part."""
    from riskloco.rl.config import ALGORITHMS

    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint (format: {got!r})")
    for key, tp in _REQUIRED.items():
        if not isinstance(ckpt.get(key), tp):
            raise CheckpointError(
                f"checkpoint {path} is damaged: {key!r} should be a {tp.__name__}, "
                f"got {type(ckpt.get(key)).__name__}"
            )
    if ckpt["algo"] not in ALGORITHMS:
        raise CheckpointError(f"checkpoint {path}: unknown algorithm {ckpt['algo']!r}")
    for key in ("iteration", "env_steps"):
        if ckpt[key] < 0 or isinstance(ckpt[key], bool):
            raise CheckpointError(
                f"checkpoint {path} is damaged: {key!r} is {ckpt[key]!r} (a count, >= 0)"
            )
    spec = ckpt["env_spec"]
    for key in ("num_obs", "num_actions"):
        if not isinstance(spec.get(key), int) or spec[key] < 1:
            raise CheckpointError(
                f"checkpoint {path} is damaged: env_spec[{key!r}] = {spec.get(key)!r}"
            )
    try:
        cfg = config_from_dict(ckpt["config"])
        cfg.validate()
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"checkpoint {path} holds an unusable config: {e}") from None
    if cfg.algo != ckpt["algo"]:
        raise CheckpointError(
            f"checkpoint {path} is inconsistent: algo {ckpt['algo']!r}, config {cfg.algo!r}"
        )
    try:
        _actor_from(ckpt, cfg)
    except (RuntimeError, KeyError, ValueError, TypeError) as e:
        first = str(e).splitlines()[0][:200]
        raise CheckpointError(
            f"checkpoint {path}: the weights do not fit the network its config describes "
            f"({cfg.policy.hidden_dims}, {spec['num_obs']} obs, {spec['num_actions']} actions): {first}"
        ) from None
    _check_finite(ckpt["model"], path, "model")
    _check_normalizers(ckpt, cfg, path)


def _check_finite(tensors: dict[str, Any], path: str | Path, part: str) -> None:
    """Every floating tensor of ``tensors`` finite, or CheckpointError naming the entry."""
    for key, v in tensors.items():
        if isinstance(v, torch.Tensor) and v.is_floating_point():
            bad = int((~torch.isfinite(v)).sum())
            if bad:
                raise CheckpointError(
                    f"checkpoint {path}: {part}[{key!r}] holds {bad} non-finite value(s) "
                    f"(NaN or inf) of {v.numel()}; the policy cannot be used"
                )


_NORMALIZERS = (
    ("obs_normalizer", "observation normaliser", "num_obs"),
    ("critic_obs_normalizer", "critic observation normaliser", "num_critic_obs"),
    ("value_normalizer", "value normaliser", None),
)


def _check_normalizers(ckpt: dict[str, Any], cfg: TrainConfig, path: str | Path) -> None:
    """The running normalisers: present when training used them (the observation one, which
    the policy applies), each with mean, var and count, finite, var and count >= 0, the
    observation ones the size of the env's observations (plus the algorithm's extra)."""
    spec, extra = ckpt["env_spec"], obs_extra_of(ckpt)
    if cfg.ppo.normalize_obs and ckpt.get("obs_normalizer") is None:
        raise CheckpointError(
            f"checkpoint {path}: its config says the policy was trained with an observation "
            "normaliser (ppo.normalize_obs), but the checkpoint holds none (obs_normalizer is "
            "missing); without it the policy would see unnormalised observations"
        )
    for key, what, size_key in _NORMALIZERS:
        st = ckpt.get(key)
        if st is None:
            continue
        if not isinstance(st, dict) or not all(
            isinstance(st.get(k), torch.Tensor) for k in ("mean", "var", "count")
        ):
            raise CheckpointError(
                f"checkpoint {path} is damaged: {key} (the {what}) needs tensors mean, var "
                "and count"
            )
        _check_finite(st, path, key)
        if bool((st["var"] < 0).any()) or float(st["count"]) < 0:
            raise CheckpointError(
                f"checkpoint {path} is damaged: {key} (the {what}) has a negative variance or count"
            )
        size = spec.get(size_key) if size_key else None
        if isinstance(size, int) and tuple(st["mean"].shape) != (size + extra,):
            raise CheckpointError(
                f"checkpoint {path}: {key} (the {what}) is for {tuple(st['mean'].shape)} "
                f"values, the env's observations have {size + extra}"
            )


def check_policy_fits(
    policy: Any,
    source: str | Path,
    env_id: str,
    num_obs: int,
    num_actions: int,
    *,
    command: str = "this command",
    kind: str = "checkpoint",
) -> None:
    """Refuse a policy made for another env than the one ``command`` runs on: the one check
    that a policy fits an env, used by evaluate, the studies, deploy and
    :func:`check_checkpoint_env`.

    Args:
        policy: an env spec dict (``env_id``, ``num_obs``, ``num_actions``, as a checkpoint
            stores it), or an object with such a dict as ``env_spec`` (what
            :func:`load_policy` returns). An object without one (a hand-built policy) is not
            checked, nor is a key the spec leaves out.
        source: the file (or label) the policy came from, named in the message.
        env_id, num_obs, num_actions: the env's id and its observation and action sizes.
        kind: what ``source`` is, for the message (``checkpoint``, ``ONNX policy``).

    Raises:
        CheckpointError (a ValueError): naming ``source``, what the policy was made for and
        what the env needs.
    """
    spec = policy if isinstance(policy, dict) else getattr(policy, "env_spec", None)
    if not isinstance(spec, dict):
        return  # a hand-built policy object: nothing to check against
    got = (spec.get("env_id"), spec.get("num_obs"), spec.get("num_actions"))
    if got[0] is not None and got[0] != env_id:
        raise CheckpointError(
            f"{kind} {source} was trained on {got[0]} (obs {got[1]}, actions {got[2]}); "
            f"{command} needs a {env_id} policy (obs {num_obs}, actions {num_actions})"
        )
    if not (_size_fits(got[1], num_obs) and _size_fits(got[2], num_actions)):
        raise CheckpointError(
            f"{kind} {source} expects obs {got[1]} and actions {got[2]}; the {env_id} "
            f"env here has obs {num_obs} and actions {num_actions} (trained on another "
            "version of the env?)"
        )


def _size_fits(got: Any, want: int) -> bool:
    """A size from a spec or a tensor shape: absent (None) fits; otherwise it must be the
    integer ``want`` (a symbolic dimension such as ``"batch"`` does not fit)."""
    if got is None:
        return True
    try:
        return int(got) == int(want)
    except (TypeError, ValueError):
        return False


def check_checkpoint_env(
    ckpt: dict[str, Any],
    path: str | Path,
    env_id: str,
    num_obs: int,
    num_actions: int,
    command: str,
) -> None:
    """:func:`check_policy_fits` on a loaded checkpoint dict's ``env_spec``."""
    check_policy_fits(ckpt["env_spec"], path, env_id, num_obs, num_actions, command=command)


def obs_extra_of(ckpt: dict[str, Any]) -> int:
    """Observation dims the algorithm appended to the env's (capped PPO's budget: 1)."""
    st = ckpt.get("algo_state")
    return int(st.get("obs_extra", 0)) if isinstance(st, dict) else 0


def alpha_conditioned(ckpt: dict[str, Any]) -> bool:
    """Whether the checkpoint is one policy for every alpha (alpha-DPPO): a family that takes
    its risk level where it is used (``CKPT@0.25``)."""
    st = ckpt.get("algo_state")
    return bool(st.get("alpha_conditioned", False)) if isinstance(st, dict) else False


def split_alpha_spec(spec: str | Path) -> tuple[str, float | None]:
    """``"run/last.pt@0.25"`` -> ``("run/last.pt", 0.25)``; a spec without ``@ALPHA`` (or a
    file whose own name holds an '@') -> ``(spec, None)``.

    Raises:
        ValueError: the text after the last '@' is not one number in (0, 1]."""
    text = str(spec)
    head, sep, tail = text.rpartition("@")
    if not sep or Path(text).exists():
        return text, None
    try:
        alpha = float(tail)
    except ValueError:
        raise ValueError(
            f"{text}: the risk level after '@' must be a number in (0, 1] (e.g. CKPT@0.25; "
            f"several as CKPT@0.05,0.25,1), got {tail!r}"
        ) from None
    if not ALPHA.ok(alpha):  # the one rule of a risk level
        raise ValueError(f"{text}: the risk level after '@' must be in (0, 1], got {tail}")
    return head, alpha


def levels_by_file(specs: Iterable[str | Path]) -> dict[str, dict[float, str]]:
    """The risk levels given of each file: ``{resolved file: {alpha: the first spec given at
    that level}}``, files and levels in the order given. A spec without ``@ALPHA`` is left
    out, as is one whose text after '@' is no level (a file whose name holds an '@' that is
    not there now, as in a study's stored episodes): the place that loads it says why.

    The one rule by which a study, the bandit and the demo tell levels of one
    alpha-conditioned network (one file, two or more levels) from a family of files."""
    out: dict[str, dict[float, str]] = {}
    for spec in specs:
        try:
            path, alpha = split_alpha_spec(spec)
        except ValueError:
            continue
        if alpha is not None:
            out.setdefault(str(Path(path).resolve()), {}).setdefault(alpha, str(spec))
    return out


def expand_alpha_specs(items: list[Any]) -> list[Any]:
    """Each ``CKPT@a1,a2,...`` becomes ``CKPT@a1``, ``CKPT@a2``, ... (other items unchanged),
    so a conditioned checkpoint enters a study as one policy per alpha."""
    out: list[Any] = []
    for it in items:
        text = str(it) if isinstance(it, str | Path) else None
        if text is None or "@" not in text or Path(text).exists():
            out.append(it)
            continue
        head, _, tail = text.rpartition("@")
        out.extend(f"{head}@{a.strip()}" for a in tail.split(",") if a.strip())
    return out


def _actor_from(ckpt: dict[str, Any], cfg: TrainConfig) -> nn.Module:
    spec = ckpt["env_spec"]
    n_in = spec["num_obs"] + obs_extra_of(ckpt)
    if alpha_conditioned(ckpt):
        actor = FiLMMLP(
            spec["num_obs"], cfg.policy.hidden_dims, spec["num_actions"], cfg.policy.activation
        )
    else:
        actor = mlp(n_in, cfg.policy.hidden_dims, spec["num_actions"], cfg.policy.activation)
    actor_sd = {k[len("actor.") :]: v for k, v in ckpt["model"].items() if k.startswith("actor.")}
    actor.load_state_dict(actor_sd)
    return actor


def rng_state() -> dict[str, Any]:
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


class Policy(nn.Module):
    """Deterministic deployable policy: ``policy(obs[N, O]) -> actions[N, A]`` (the Gaussian's
    mean), the observation normaliser applied inside.

    Attributes: ``alpha`` (1.0 for plain PPO), ``algo``, ``name``, ``env_spec``, ``config``.
    ``extra_obs[E]`` (capped PPO): the algorithm's appended observation, the remaining budget
    (C - R) * obs_scale. Fed the rewards (:meth:`observe`, which every evaluation loop of the
    project calls through :func:`feed_rewards`) the policy keeps each world's running return R
    as training did; without a feed (a robot) it sees the budget of an episode's start, C.
    """

    def __init__(
        self,
        actor: nn.Module,
        obs_norm: RunningNorm | None,
        alpha: float,
        algo: str,
        name: str,
        env_spec: dict,
        config: TrainConfig | None = None,
        extra_obs: Tensor | None = None,
    ):
        super().__init__()
        self.actor = actor
        self.extra_obs = extra_obs
        self.obs_norm = obs_norm if obs_norm is not None else nn.Identity()
        self.alpha, self.algo, self.name, self.env_spec, self.config = (
            alpha,
            algo,
            name,
            env_spec,
            config,
        )
        self.eval()
        #: capped PPO: (cap C, obs_scale) of the budget feature; None for every other policy
        self.budget: tuple[float, float] | None = None
        self._run_ret: Tensor | None = None

    @property
    def needs_rewards(self) -> bool:
        """Whether the policy's input depends on the rewards so far (capped PPO's budget)."""
        return self.budget is not None and math.isfinite(self.budget[0])

    def observe(self, reward: Tensor, done: Tensor) -> None:
        """After each env step: each world's reward r[N] and episode end done[N] (the running
        return restarts at 0 in the worlds that ended). A no-op for a policy that does not
        need it."""
        if not self.needs_rewards:
            return
        r = torch.as_tensor(reward, dtype=torch.float32).reshape(-1)
        d = torch.as_tensor(done, dtype=torch.bool).reshape(-1)
        run = self._run_ret if self._run_ret is not None else torch.zeros_like(r)
        run = run + r
        self._run_ret = torch.where(d, torch.zeros_like(run), run)

    def reset_rewards(self) -> None:
        """Forget the running returns (a new batch of episodes starts)."""
        self._run_ret = None

    def forward(self, obs: Tensor, rows: Tensor | None = None) -> Tensor:
        """Actions for ``obs[M, O]``; ``rows[M]`` (capped PPO fed rewards for all N worlds):
        the worlds the M rows are, when the policy acts on a subset of them."""
        with torch.no_grad():
            obs = obs.to(torch.float32)
            if self.extra_obs is not None:
                extra = self.extra_obs.expand(*obs.shape[:-1], -1)
                run = self._run_ret
                if run is not None and rows is not None:
                    run = run[rows]
                if self.needs_rewards and run is not None and obs.dim() == 2:
                    if run.shape[0] != obs.shape[0]:
                        raise ValueError(
                            f"{self.name}: rewards were fed for {run.shape[0]} worlds, the "
                            f"observation has {obs.shape[0]} rows; call reset_rewards()"
                        )
                    cap, scale = self.budget  # type: ignore[misc]
                    extra = ((cap - run) * scale).unsqueeze(-1)
                obs = torch.cat([obs, extra], -1)
            return self.actor(self.obs_norm(obs))

    def __repr__(self) -> str:
        return f"Policy(name={self.name!r}, algo={self.algo!r}, alpha={self.alpha})"


def policy_from_checkpoint(
    ckpt: dict[str, Any], alpha: float | None = None, source: str = "checkpoint"
) -> Policy:
    """The deterministic policy of a checkpoint; a conditioned one (:func:`alpha_conditioned`)
    at risk level ``alpha``, which it needs, and a plain one refuses an ``alpha``.

    Raises:
        CheckpointError: an alpha for a plain policy, or none for a conditioned one (naming
            ``source``)."""
    cfg = config_from_dict(ckpt["config"])
    spec = ckpt["env_spec"]
    cond = alpha_conditioned(ckpt)
    if cond and alpha is None:
        raise CheckpointError(
            f"{source} is one {ckpt['algo']} policy for every alpha: give its risk level as "
            f"{source}@ALPHA (e.g. @0.25; several as @0.05,0.25,1)"
        )
    if not cond and alpha is not None:
        raise CheckpointError(
            f"{source}@{alpha:g}: {source} is a {ckpt['algo']} policy trained at alpha "
            f"{cfg.alpha:g}; only an alpha-conditioned checkpoint (--algo alpha-dppo) takes @ALPHA"
        )
    actor = _actor_from(ckpt, cfg)
    n_extra = obs_extra_of(ckpt)
    norm = None
    if ckpt.get("obs_normalizer") is not None:
        norm = RunningNorm(spec["num_obs"] + n_extra)
        norm.load_state_dict(ckpt["obs_normalizer"])
    if cond:
        assert alpha is not None
        floor = float(ckpt["algo_state"].get("alpha_min", 0.05))
        extra = alpha_feature(alpha, floor).reshape(1)
        name = f"{ckpt.get('name', '')}@{alpha:g}"
        return Policy(actor, norm, float(alpha), ckpt["algo"], name, spec, cfg, extra)
    extra = None
    if n_extra:  # capped PPO: the budget at an episode's start, C * obs_scale (0 without a cap)
        st = ckpt["algo_state"]
        cap = float(st.get("cap", float("inf")))
        value = cap * float(st.get("obs_scale", 1.0)) if math.isfinite(cap) else 0.0
        extra = torch.full((n_extra,), value)
    pol = Policy(actor, norm, cfg.alpha, ckpt["algo"], ckpt.get("name", ""), spec, cfg, extra)
    if n_extra:
        pol.budget = (cap, float(st.get("obs_scale", 1.0)))
    return pol


def feed_rewards(policy: Any, reward: Tensor, done: Tensor) -> None:
    """``policy.observe(reward, done)`` when the policy has it (capped PPO's running return);
    every evaluation loop calls this after each env step."""
    observe = getattr(policy, "observe", None)
    if observe is not None:
        observe(reward, done)


def reset_rewards(policy: Any) -> None:
    """``policy.reset_rewards()`` when the policy has it; evaluation loops call this before
    their first step."""
    fn = getattr(policy, "reset_rewards", None)
    if fn is not None:
        fn()


def load_policy(path: str | Path, alpha: float | None = None) -> Policy:
    """Deployable deterministic policy from a checkpoint file (see :class:`Policy`); an
    alpha-conditioned checkpoint at ``alpha`` or at the risk level of a ``PATH@ALPHA`` spec."""
    if alpha is None:
        path, alpha = split_alpha_spec(path)
    return policy_from_checkpoint(load_checkpoint(path), alpha, str(path))


# --------------------------------------------------------------------------- payload


def build_checkpoint(
    algo: Any,
    cfg: TrainConfig,
    *,
    name: str,
    iteration: int,
    env_steps: int,
    env_spec: dict[str, Any],
    env_state: dict[str, Any] | None,
    runner_state: dict[str, Any],
) -> dict[str, Any]:
    """The checkpoint payload (format ``riskloco-ckpt-v1``) of a training algorithm.

    Args:
        algo: the :class:`riskloco.rl.algorithms.PPO` (its model, optimiser, lr, normalisers
            and ``algo_state()``); cfg: the run's config; name: the run's name;
        iteration, env_steps: counters; env_spec: the env's sizes and config;
        env_state: ``env.state_dict()`` (RNG streams, curriculum) or None;
        runner_state: the runner's resume data (last observations, per-env running state).
    """
    from riskloco.rl.config import config_to_dict

    norm = lambda n: None if n is None else n.state_dict()  # noqa: E731
    return {
        "format": FORMAT,
        "name": name,
        "model": algo.model.state_dict(),
        "optimizer": algo.optimizer.state_dict(),
        "learning_rate": algo.lr,
        "obs_normalizer": norm(algo.obs_norm),
        "critic_obs_normalizer": norm(algo.critic_obs_norm),
        "value_normalizer": norm(algo.value_norm),
        "algo": cfg.algo,
        "algo_state": algo.algo_state(),
        "iteration": int(iteration),
        "env_steps": int(env_steps),
        "rng": rng_state(),
        "config": config_to_dict(cfg),
        "env_spec": env_spec,
        "env_state": env_state,
        "runner_state": runner_state,
    }


def _is_tensor_dict(v: Any) -> bool:
    return isinstance(v, dict) and all(isinstance(x, torch.Tensor) for x in v.values())


def _optimizer_problem(opt: Any) -> str | None:
    if opt is None:
        return "'optimizer' is missing (the optimiser's state, which a resume continues)"
    groups = opt.get("param_groups") if isinstance(opt, dict) else None
    if (
        not isinstance(opt, dict)
        or not isinstance(opt.get("state"), dict)
        or not isinstance(groups, list)
        or not groups
        or not all(isinstance(g, dict) and isinstance(g.get("params"), list) for g in groups)
    ):
        return (
            f"'optimizer' should be a dict with 'state' (a dict) and 'param_groups' (a list of "
            f"dicts with 'params'), got {_shape_of(opt)}"
        )
    for k, st in opt["state"].items():
        if not isinstance(st, dict):
            return f"'optimizer' state of parameter {k!r} should be a dict, got {_shape_of(st)}"
    return None


def _shape_of(v: Any) -> str:
    if isinstance(v, dict):
        return "a dict with keys " + (", ".join(map(repr, list(v)[:6])) or "none")
    return type(v).__name__


def _rng_problem(rng: Any) -> str | None:
    if rng is None:
        return None  # a resume without it draws fresh streams (as documented for memory loads)
    if not isinstance(rng, dict):
        return f"'rng' should be a dict of torch, numpy and python states, got {_shape_of(rng)}"
    want = {"torch": torch.Tensor, "numpy": tuple, "python": tuple}
    for key, tp in want.items():
        if not isinstance(rng.get(key), tp):
            return f"'rng'[{key!r}] should be a {tp.__name__}, got {_shape_of(rng.get(key))}"
    return None


def _runner_state_problem(rs: Any) -> str | None:
    if rs is None:
        return None
    if not isinstance(rs, dict):
        return f"'runner_state' should be a dict, got {_shape_of(rs)}"
    if rs.get("exact") and rs.get("obs") is not None:
        for key in ("obs", "critic_obs"):
            if not isinstance(rs.get(key), torch.Tensor):
                return f"'runner_state'[{key!r}] should be a tensor, got {_shape_of(rs.get(key))}"
    return None


def check_resumable(ckpt: dict[str, Any], path: str | Path) -> None:
    """The parts a resume needs beyond a policy (which :func:`validate_checkpoint` checked):
    the optimiser's state, the learning rate, the RNG states, the runner's and the env's state
    and the algorithm's state, each of the type :func:`build_checkpoint` writes. Raises
    :class:`CheckpointError` naming ``path`` and every damaged part."""
    bad = []
    for problem in (
        _optimizer_problem(ckpt.get("optimizer")),
        _rng_problem(ckpt.get("rng")),
        _runner_state_problem(ckpt.get("runner_state")),
    ):
        if problem is not None:
            bad.append(problem)
    lr = ckpt.get("learning_rate")
    if lr is not None and not (
        isinstance(lr, int | float) and not isinstance(lr, bool) and math.isfinite(lr) and lr > 0
    ):
        bad.append(f"'learning_rate' should be a finite number > 0, got {lr!r}")
    for key in ("algo_state", "env_state"):
        v = ckpt.get(key)
        if v is not None and not isinstance(v, dict):
            bad.append(f"{key!r} should be a dict, got {_shape_of(v)}")
    if bad:
        raise CheckpointError(f"checkpoint {path} cannot be resumed: {'; '.join(bad)}")


def _check_optimizer_fits(saved: dict[str, Any], optimizer: Any, path: str | Path) -> None:
    """The saved optimiser state has the live optimiser's parameter groups (their number and
    sizes) and, per parameter, moments of the parameter's shape."""
    live = optimizer.param_groups
    got = [len(g["params"]) for g in saved["param_groups"]]
    want = [len(g["params"]) for g in live]
    if got != want:
        raise CheckpointError(
            f"checkpoint {path}: 'optimizer' does not fit the network: {len(got)} parameter "
            f"group(s) of {got} parameters saved, the algorithm has {len(want)} of {want}"
        )
    params = [p for g in live for p in g["params"]]
    ids = [i for g in saved["param_groups"] for i in g["params"]]
    for pid, p in zip(ids, params, strict=True):
        for name, v in (saved["state"].get(pid) or {}).items():
            if isinstance(v, torch.Tensor) and v.dim() > 0 and tuple(v.shape) != tuple(p.shape):
                raise CheckpointError(
                    f"checkpoint {path}: 'optimizer' state {name!r} of parameter {pid} has shape "
                    f"{tuple(v.shape)}, the parameter {tuple(p.shape)}"
                )


def restore_algorithm(algo: Any, ckpt: dict[str, Any], path: str | Path = "<checkpoint>") -> None:
    """Load a checkpoint's model, optimiser, learning rate, normalisers and risk state into
    ``algo`` (the inverse of :func:`build_checkpoint` for the algorithm's part). A part that
    does not fit raises :class:`CheckpointError` naming ``path`` and the part."""
    check_resumable(ckpt, path)

    def part(name: str, fn: Any, *args: Any) -> None:
        try:
            fn(*args)
        except (RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError) as e:
            if isinstance(e, CheckpointError):
                raise
            first = (str(e).splitlines() or [type(e).__name__])[0][:300]
            raise CheckpointError(
                f"checkpoint {path}: {name} cannot be restored ({type(e).__name__}: {first})"
            ) from None

    part("'model'", algo.model.load_state_dict, ckpt["model"])
    _check_optimizer_fits(ckpt["optimizer"], algo.optimizer, path)
    part("'optimizer'", algo.optimizer.load_state_dict, ckpt["optimizer"])
    algo.lr = float(ckpt.get("learning_rate", algo.optimizer.param_groups[0]["lr"]))
    for g in algo.optimizer.param_groups:
        g["lr"] = algo.lr
    for norm, key in (
        (algo.obs_norm, "obs_normalizer"),
        (algo.critic_obs_norm, "critic_obs_normalizer"),
        (algo.value_norm, "value_normalizer"),
    ):
        if norm is not None and ckpt.get(key) is not None:
            part(repr(key), norm.load_state_dict, ckpt[key])
    part("'algo_state'", algo.load_algo_state, ckpt.get("algo_state") or {})

"""Field domains: what values a config field (or a command's flag) may take, declared once on
the field itself and checked by one function.

A field says its domain in its type: ``gamma: Annotated[float, Real(0, 1)] = 0.99``. The
domain is then enforced

* when a config is built (:class:`Checked` configs call :func:`check_fields` from
  ``__post_init__``: a library call that builds ``PPOConfig(gamma=2)`` fails at once, naming
  ``PPOConfig.gamma``);
* by ``validate()``, which walks the whole tree (:func:`check_tree`) and names each field by
  its command-line flag (``--ppo.gamma``); the CLI, a resumed checkpoint's config and the
  library's entry points (``train``, ``Runner``, ``VelocityEnv``) all pass through it;
* for a command's own flags, by :func:`check_params` on the parsed arguments.

Paths are domains too (:mod:`riskloco.paths`: ``InputFile``, ``Checkpoint``, ``CsvFile``,
``InputDir``, ``OutputFile``, ``OutputDir``): their form (a non-empty string) is checked like
any value; what the file system says about them (missing, a folder, a device, not writable,
...) is checked where a value enters from the command line: :func:`check_params` after every
value's domain, :func:`check_tree_paths` for a config tree.

While the command line is parsed (:func:`deferred`) the construction checks wait, so that a
bad flag is reported by ``validate()`` as one line naming the flag rather than by the parser.

Every domain also says in words what it allows (:meth:`Domain.describe`), which is what the
message shows: ``--ppo.gamma must be a number in [0, 1], got 1.5``.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import inspect
import math
import typing
from collections.abc import Callable, Iterator
from typing import Any

__all__ = [
    "comma_list",
    "Domain",
    "DomainError",
    "Real",
    "Int",
    "OneOf",
    "Pair",
    "Each",
    "Maybe",
    "Text",
    "FolderName",
    "SEED",
    "Checked",
    "check_fields",
    "check_tree",
    "check_tree_paths",
    "check_path_value",
    "check_params",
    "check_value",
    "check_count",
    "command",
    "deferred",
    "undeferred",
    "domain_fields",
    "flag_name",
    "aliases_of",
]

#: seeds are 32-bit (numpy's legacy seeding and MuJoCo's take 2^32 values; a larger seed
#: would alias a smaller one)
SEED_MAX = 2**32 - 1


def comma_list(text: str) -> list[str]:
    """The names of a comma-separated flag (``"flat, ramp,"`` -> ``["flat", "ramp"]``)."""
    return [x.strip() for x in text.split(",") if x.strip()]


class DomainError(ValueError):
    """A value outside its field's domain; the message names the field (a flag) and what is
    allowed. ``flag``, ``value`` and ``allowed`` are kept for callers."""

    def __init__(self, flag: str, value: Any, allowed: str, item: Any = None):
        got = f"{value!r}" if item is None else f"{item!r} in {value!r}"
        super().__init__(f"{flag} must be {allowed}, got {got}")
        self.flag, self.value, self.allowed = flag, value, allowed


class Domain:
    """A set of allowed values. ``ok(v)`` says whether ``v`` is in it; ``describe()`` says in
    words what is ("a number in [0, 1]")."""

    def ok(self, v: Any) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def culprit(self, v: Any) -> Any:
        """The item of ``v`` that is out of the domain, when ``v`` holds several (None:
        ``v`` as a whole)."""
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()})"


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _g(x: float) -> str:
    return f"{x:g}" if math.isfinite(x) else ("inf" if x > 0 else "-inf")


@dataclasses.dataclass(frozen=True, repr=False)
class Real(Domain):
    """A finite number in [lo, hi] (``lo_open`` / ``hi_open``: the bound excluded). NaN and
    infinities are never in it."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def ok(self, v: Any) -> bool:
        if not _num(v) or not math.isfinite(v):
            return False
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def describe(self) -> str:
        lo_inf, hi_inf = math.isinf(self.lo), math.isinf(self.hi)
        if lo_inf and hi_inf:
            return "a finite number"
        if hi_inf:
            return f"a finite number {'>' if self.lo_open else '>='} {_g(self.lo)}"
        if lo_inf:
            return f"a finite number {'<' if self.hi_open else '<='} {_g(self.hi)}"
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"a number in {left}{_g(self.lo)}, {_g(self.hi)}{right}"


@dataclasses.dataclass(frozen=True, repr=False)
class Int(Domain):
    """An integer (not a bool) in [lo, hi]."""

    lo: int = 0
    hi: int | None = None

    def ok(self, v: Any) -> bool:
        if not isinstance(v, int) or isinstance(v, bool):
            return False
        return v >= self.lo and (self.hi is None or v <= self.hi)

    def describe(self) -> str:
        if self.hi is None:
            return f"an integer >= {self.lo}"
        return f"an integer in [{self.lo}, {self.hi}]"


@dataclasses.dataclass(frozen=True, repr=False)
class OneOf(Domain):
    """One of a few values."""

    values: tuple[Any, ...]

    def ok(self, v: Any) -> bool:
        return any(v == x and type(v) is type(x) for x in self.values) or (
            isinstance(v, str) and v in self.values
        )

    def describe(self) -> str:
        return "one of " + ", ".join(map(str, self.values))


@dataclasses.dataclass(frozen=True, repr=False)
class Pair(Domain):
    """A (low, high) pair, each in ``elem``, with low <= high (low < high when ``strict``)."""

    elem: Domain = dataclasses.field(default_factory=Real)
    strict: bool = False

    def ok(self, v: Any) -> bool:
        if not isinstance(v, tuple | list) or len(v) != 2:
            return False
        lo, hi = v
        if not (self.elem.ok(lo) and self.elem.ok(hi)):
            return False
        return lo < hi if self.strict else lo <= hi

    def describe(self) -> str:
        order = "low < high" if self.strict else "low <= high"
        return f"a pair (low, high) with {order}, each {self.elem.describe()}"


@dataclasses.dataclass(frozen=True, repr=False)
class Each(Domain):
    """A tuple whose every item is in ``elem``, with ``min_len`` to ``max_len`` items (``n``:
    exactly n)."""

    elem: Domain = dataclasses.field(default_factory=Real)
    min_len: int = 1
    max_len: int | None = None
    n: int | None = None

    def ok(self, v: Any) -> bool:
        if not isinstance(v, tuple | list):
            return False
        lo, hi = (self.n, self.n) if self.n is not None else (self.min_len, self.max_len)
        if len(v) < lo or (hi is not None and len(v) > hi):
            return False
        return all(self.elem.ok(x) for x in v)

    def culprit(self, v: Any) -> Any:
        if isinstance(v, tuple | list):
            for x in v:
                if not self.elem.ok(x):
                    return x
        return None

    def describe(self) -> str:
        if self.n is not None:
            count = f"{self.n} values"
        elif self.max_len is None:
            count = f"at least {self.min_len} value{'s' if self.min_len != 1 else ''}"
        else:
            count = f"{self.min_len} to {self.max_len} values"
        return f"{count}, each {self.elem.describe()}"


@dataclasses.dataclass(frozen=True, repr=False)
class Maybe(Domain):
    """None, or a value in ``inner``."""

    inner: Domain

    def ok(self, v: Any) -> bool:
        return v is None or self.inner.ok(v)

    def culprit(self, v: Any) -> Any:
        return None if v is None else self.inner.culprit(v)

    def describe(self) -> str:
        return f"None or {self.inner.describe()}"


@dataclasses.dataclass(frozen=True, repr=False)
class Text(Domain):
    """A string (non-empty unless ``empty``) without control characters."""

    empty: bool = False

    def ok(self, v: Any) -> bool:
        if not isinstance(v, str) or (not self.empty and not v.strip()):
            return False
        return not any(ord(c) < 32 for c in v)

    def describe(self) -> str:
        return "a string" + ("" if self.empty else " (not empty or blank)")


@dataclasses.dataclass(frozen=True, repr=False)
class FolderName(Domain):
    """A plain folder name: not empty, no '/', no leading '.', no leading or trailing
    whitespace, no control characters, at most 255 bytes."""

    def ok(self, v: Any) -> bool:
        if not isinstance(v, str) or not v or v != v.strip() or v.startswith("."):
            return False
        if "/" in v or "\\" in v or any(ord(c) < 32 for c in v):
            return False
        return len(v.encode("utf-8", "surrogateescape")) <= 255

    def describe(self) -> str:
        return (
            "a plain folder name (no '/', not starting with '.', no leading or trailing "
            "spaces, at most 255 bytes)"
        )


#: the one seed domain: every seed of the project is a 32-bit unsigned integer
SEED = Int(0, SEED_MAX)


# -- where the domains are declared --------------------------------------------------------------


def _domain_in(hint: Any) -> Domain | None:
    """The domain a type hint declares: a :class:`Domain` in its ``Annotated`` metadata, or
    for a ``Literal[...]`` (bare or annotated without a domain) :class:`OneOf` its values, so
    a choice is checked where it enters like a number (the command line's parser checks it
    too; a library caller's config is checked by the same rule)."""
    if typing.get_origin(hint) is typing.Annotated:
        for m in hint.__metadata__:
            if isinstance(m, Domain):
                return m
        hint = typing.get_args(hint)[0]
    if typing.get_origin(hint) is typing.Literal:
        return OneOf(tuple(typing.get_args(hint)))
    return None


def aliases_of(hint: Any) -> tuple[str, ...]:
    """The flag aliases a field declares with ``tyro.conf.arg(aliases=...)``."""
    if typing.get_origin(hint) is typing.Annotated:
        for m in hint.__metadata__:
            al = getattr(m, "aliases", None)
            if al:
                return tuple(al)
    return ()


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    got = _HINTS.get(cls)
    if got is None:
        got = typing.get_type_hints(cls, include_extras=True)
        _HINTS[cls] = got
    return got


def domain_fields(cls: type) -> list[tuple[str, Domain | None, Any]]:
    """``(name, domain or None, type hint)`` of every field of the dataclass ``cls``."""
    hints = _hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name)
        dom = _domain_in(hint) or f.metadata.get("domain")
        out.append((f.name, dom, hint))
    return out


def flag_name(prefix: str, name: str) -> str:
    """The command-line flag of field ``name`` under ``prefix`` (``--ppo.`` + ``gamma`` ->
    ``--ppo.gamma``; underscores become hyphens as in tyro's flags). A prefix that is no flag
    (``PPOConfig.``, ``commands.``) keeps the field's own name."""
    return prefix + (name.replace("_", "-") if prefix.startswith("--") else name)


def _label(prefix: str, name: str, hint: Any) -> str:
    flag = flag_name(prefix, name)
    al = aliases_of(hint)
    return f"{flag} ({', '.join(al)})" if al and prefix.startswith("--") else flag


def check_count(label: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int when it is an integer (not a bool; numpy integers too) >= ``minimum``;
    else :class:`DomainError` naming ``label`` (``"n must be an integer >= 1, got 0"``). The
    one check of a count argument (worlds, trials, seeds, steps) outside a config field."""
    from numbers import Integral

    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise DomainError(label, _plain(value), Int(minimum).describe())
    return int(value)


def check_value(label: str, domain: Domain, value: Any) -> None:
    """Raise :class:`DomainError` naming ``label`` unless ``value`` is in ``domain``."""
    if not domain.ok(value):
        raise DomainError(label, _plain(value), domain.describe(), domain.culprit(value))


def _rules(obj: Any, prefix: str) -> None:
    """A config's rules between its own fields: ``cross_checks(flag)`` where it has one."""
    fn = getattr(obj, "cross_checks", None)
    if callable(fn):
        fn(lambda name: flag_name(prefix, name))


def _plain(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


# -- the checks -----------------------------------------------------------------------------------

_DEFER: contextvars.ContextVar[bool] = contextvars.ContextVar("riskloco_defer", default=False)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold the construction-time checks while the command line is parsed (the parser builds
    configs from raw flags; ``validate()`` or :func:`check_params` then names the flag)."""
    token = _DEFER.set(True)
    try:
        yield
    finally:
        _DEFER.reset(token)


@contextlib.contextmanager
def undeferred() -> Iterator[None]:
    """Construction-time checks on again (the command's body, after parsing)."""
    token = _DEFER.set(False)
    try:
        yield
    finally:
        _DEFER.reset(token)


def check_fields(obj: Any, prefix: str | None = None) -> None:
    """Check the fields of the dataclass instance ``obj`` against their domains (not the
    nested configs: they checked themselves when built). Named ``ClassName.field`` unless
    ``prefix`` is given. A no-op while :func:`deferred`."""
    if _DEFER.get():
        return
    pre = f"{type(obj).__name__}." if prefix is None else prefix
    for name, dom, _ in domain_fields(type(obj)):
        if dom is not None:
            check_value(f"{pre}{name}", dom, getattr(obj, name))
    _rules(obj, pre)


def check_tree(obj: Any, prefix: str = "--") -> None:
    """Check every field of the dataclass tree ``obj``, each named by its flag
    (``prefix`` + the dotted field path, underscores as hyphens). The first field outside its
    domain raises :class:`DomainError`."""
    for name, dom, hint in domain_fields(type(obj)):
        value = getattr(obj, name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_tree(value, flag_name(prefix, name) + ".")
        elif dom is not None:
            check_value(_label(prefix, name, hint), dom, value)
    _rules(obj, prefix)


def check_params(fn: Callable[..., Any], values: dict[str, Any], prefix: str = "--") -> None:
    """Check a command's parsed arguments against the domains its signature declares
    (``seed: Annotated[int, SEED]``); a dataclass argument is checked as a tree (its fields are
    flags without a prefix when the parameter is declared with ``tyro.conf.arg(name="")``).
    The paths (:mod:`riskloco.paths`) are checked on the file system after every value."""
    hints = typing.get_type_hints(fn, include_extras=True)
    paths: list[tuple[str, Any, Any]] = []
    for name in inspect.signature(fn).parameters:
        if name not in values:
            continue
        value, hint = values[name], hints.get(name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            named = _arg_name(hint)
            pre = prefix if named == "" else flag_name(prefix, named or name) + "."
            check_tree(value, pre)
            validate = getattr(value, "validate", None)
            if callable(validate):
                validate()
            paths.append((pre, None, value))
            continue
        dom = _domain_in(hint)
        if dom is not None:
            check_value(flag_name(prefix, name), dom, value)
            if _path_domain(dom):
                paths.append((_path_label(prefix, name, hint, dom), dom, value))
    # the file system last: every value's domain first (a bad number is named before a
    # missing file), then each path in the order of the flags
    for label, dom, value in paths:
        if dom is None:
            check_tree_paths(value, label)
        else:
            check_path_value(label, dom, value)


def _path_domain(dom: Domain | None) -> bool:
    while isinstance(dom, Maybe | Each):
        dom = dom.inner if isinstance(dom, Maybe) else dom.elem
    return dom is not None and callable(getattr(dom, "check_path", None))


def check_path_value(label: str, domain: Domain, value: Any) -> None:
    """The file-system check of a path domain (:mod:`riskloco.paths`; ``Maybe`` and ``Each``
    of one too): raises :class:`riskloco.io.PathError` naming ``label`` and the path. A no-op
    for a domain that is no path."""
    if value is None:
        return
    if isinstance(domain, Maybe):
        check_path_value(label, domain.inner, value)
    elif isinstance(domain, Each):
        for item in value:
            check_path_value(label, domain.elem, item)
    elif callable(getattr(domain, "check_path", None)):
        domain.check_path(label, value)  # type: ignore[attr-defined]


def check_tree_paths(obj: Any, prefix: str = "--") -> None:
    """The file-system checks of every path field of the dataclass tree ``obj``, each named
    by its flag (run after :func:`check_tree`: the values' forms are known good)."""
    for name, dom, hint in domain_fields(type(obj)):
        value = getattr(obj, name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_tree_paths(value, flag_name(prefix, name) + ".")
        elif _path_domain(dom):
            check_path_value(_label(prefix, name, hint), dom, value)  # type: ignore[arg-type]


def _positional(hint: Any) -> bool:
    return typing.get_origin(hint) is typing.Annotated and any(
        "Positional" in repr(m) for m in hint.__metadata__
    )


def _path_label(prefix: str, name: str, hint: Any, dom: Domain) -> str:
    """A path flag's label: ``--out``; a positional argument is named by its kind
    (``checkpoint``, ``CSV``)."""
    if not _positional(hint):
        return flag_name(prefix, name)
    while isinstance(dom, Maybe | Each):
        dom = dom.inner if isinstance(dom, Maybe) else dom.elem
    return str(getattr(dom, "what", name))


def command(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` (a command whose signature tyro parses) with its parsed arguments checked
    against their domains (:func:`check_params`) before its body runs, the construction checks
    back on (a command is parsed under :func:`deferred`). The signature stays ``fn``'s."""

    @functools.wraps(fn)
    def checked(*args: Any, **kwargs: Any) -> Any:
        with undeferred():
            bound = inspect.signature(fn).bind_partial(*args, **kwargs)
            check_params(fn, dict(bound.arguments))
            return fn(*args, **kwargs)

    return checked


def _arg_name(hint: Any) -> str | None:
    if typing.get_origin(hint) is typing.Annotated:
        for m in hint.__metadata__:
            if hasattr(m, "name") and hasattr(m, "aliases"):
                return m.name
    return None


class Checked:
    """Mix-in of a frozen config dataclass: building it checks its fields' domains
    (:func:`check_fields`). A subclass with a ``__post_init__`` of its own calls
    ``super().__post_init__()``."""

    def __post_init__(self) -> None:
        check_fields(self)

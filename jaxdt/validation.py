"""One way to reject a bad setting: a one-line ``ValueError`` that names the field and the value.

Configs (``ScenarioConfig``, ``PPOConfig``, ``SlamConfig``, ...) and the CLI all validate with
these helpers, so every bad setting reads the same whichever door it came through::

    check("PPOConfig", "gamma", "abc", is_number("abc"), "a number in (0, 1]")
    # ValueError: PPOConfig.gamma='abc' must be a number in (0, 1]
    unknown("ppo", "num_env", ["num_envs", "num_steps"])
    # ValueError: unknown setting ppo.num_env: did you mean ppo.num_envs?

Errors are raised at construction time, before any array is built or anything is compiled, so
the message can name the field instead of surfacing from deep inside a jitted function.
"""

from __future__ import annotations

import difflib
import math
import numbers
import types
import typing
from collections.abc import Iterable
from typing import Any


def is_int(x: Any) -> bool:
    """An integer (``int`` or a NumPy integer scalar) that is not a ``bool``: ``True`` is an
    ``int`` in Python but never a count here."""
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def is_number(x: Any) -> bool:
    """A finite real number (``int``, ``float`` or a NumPy scalar) that is not a ``bool``: NaN
    and inf are rejected, so every range check after it compares real values."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def in_range(x: Any, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> bool:
    """``x`` is a finite number in the interval; open ends exclude the end point."""
    if not is_number(x):
        return False
    above = x > lo if lo_open else x >= lo
    below = x < hi if hi_open else x <= hi
    return above and below


def interval(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> str:
    """``"[0, 1)"``-style text of an interval, for ``expected``."""
    return f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"


def qualified(owner: str, name: str) -> str:
    """``"ppo", "gamma"`` -> ``"ppo.gamma"``; an empty owner (CLI top level) -> ``"gamma"``."""
    return f"{owner}.{name}" if owner else name


def check(owner: str, name: str, value: Any, ok: bool, expected: str) -> None:
    """Raise ``ValueError("Owner.name=value must be expected")`` unless ``ok``.

    ``owner`` is the class (``"PPOConfig"``) or the CLI prefix (``"ppo"``, ``""`` for the top
    level) the user wrote.
    """
    if not ok:
        raise ValueError(f"{qualified(owner, name)}={value!r} must be {expected}")


def closest(key: str, valid: Iterable[str]) -> str | None:
    """The valid key nearest to a misspelt one (``difflib``), or None if nothing is close."""
    match = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)
    return match[0] if match else None


def unknown(owner: str, key: str, valid: Iterable[str], what: str = "setting") -> ValueError:
    """The error for a key that is not a field of ``owner``: names the closest valid key, or
    lists them all when none is close.

    Returned, not raised, so that callers write ``raise unknown(...)`` and linters see the raise.
    """
    valid = sorted(valid)
    near = closest(key, valid)
    hint = f"did you mean {qualified(owner, near)}?" if near else f"valid: {valid}"
    return ValueError(f"unknown {what} {qualified(owner, key)}: {hint}")


def check_keys(
    owner: str, given: Iterable[str], valid: Iterable[str], what: str = "setting"
) -> None:
    """Raise ``unknown(...)`` for the first (sorted) key of ``given`` not in ``valid``."""
    valid = set(valid)
    for key in sorted(given):
        if key not in valid:
            raise unknown(owner, key, valid, what)


_TYPES = {
    int: (is_int, "an integer"),
    float: (is_number, "a finite number"),
    bool: (lambda v: isinstance(v, bool), "a bool (true or false)"),
    str: (lambda v: isinstance(v, str), "a string"),
    dict: (lambda v: isinstance(v, dict), "a dict (JSON object)"),
}


def check_types(owner: str, cls: type, values: dict) -> None:
    """Check ``values`` against the annotations of dataclass ``cls`` (``int``, ``float``,
    ``bool``, ``str``, ``dict`` and ``X | None``), before the class's own range checks compare
    them: a string reaching ``x > 0`` would fail with a ``TypeError`` that names no field.
    Fields with other annotations are left to the class."""
    hints = typing.get_type_hints(cls)
    for name, value in values.items():
        tp = hints.get(name)
        args = typing.get_args(tp)
        optional = isinstance(tp, types.UnionType) and len(args) == 2 and type(None) in args
        if optional:
            if value is None:
                continue
            tp = next(a for a in args if a is not type(None))
        if tp not in _TYPES:
            continue
        ok, expected = _TYPES[tp]
        check(owner, name, value, ok(value), f"null or {expected}" if optional else expected)

"""The valid range of a numeric setting, declared once beside its field.

A settings dataclass marks each numeric field with a :class:`Range` in its annotation::

    alpha: Annotated[float, Range(ge=0, le=1)] = 0.25
    timesteps: Annotated[dict[Phase, int], Range(ge=0)] = field(default_factory=...)

The range applies to the number, to each number of a tuple or list, to each value of a
table (a dict), and not to None (``int | None``: None is the field's "default"). NaN and
±inf are outside every range. Two readers, one declaration: the registry checks each value it
loads against it (``specs._check_settings``, a line naming the file and the key), and every
settings dataclass's ``__post_init__`` calls :func:`check_ranges` after ``base.check_choices``,
so settings rebuilt from a stored run's JSON (``specs.settings_from_json``) or built in a
notebook are checked the same way. Rules across fields stay in ``__post_init__``.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any


@dataclass(frozen=True)
class Range:
    """Valid values of a number: each bound inclusive (``ge``, ``le``), exclusive (``gt``,
    ``lt``) or absent; always finite. ``why``: said after the range when a value is refused."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    why: str = ""

    def holds(self, value: float) -> bool:
        """Whether ``value`` (a number) is in the range; NaN and ±inf never are."""
        if not math.isfinite(value):
            return False
        return not ((self.ge is not None and value < self.ge) or (self.gt is not None and value <= self.gt)
                    or (self.le is not None and value > self.le) or (self.lt is not None and value >= self.lt))

    @property
    def text(self) -> str:
        """``at least 1``, ``≥ 0``, ``> 0``, ``in [0, 1]``, ``in (0, 1)``, ``a finite number``."""
        low = ("[", self.ge) if self.ge is not None else ("(", self.gt) if self.gt is not None else None
        high = ("]", self.le) if self.le is not None else (")", self.lt) if self.lt is not None else None
        if low is not None and high is not None:
            return f"in {low[0]}{low[1]:g}, {high[1]:g}{high[0]}"
        if low is not None:
            if low[0] == "(":
                return f"> {low[1]:g}"
            return "≥ 0" if low[1] == 0 else f"at least {low[1]:g}"
        if high is not None:
            return f"< {high[1]:g}" if high[0] == ")" else f"at most {high[1]:g}"
        return "a finite number"

    def problem(self, name: str, value: Any) -> str | None:
        """Why ``value`` of setting ``name`` is refused (``alpha = -0.5: must be in [0, 1]``;
        ``timesteps.reach = -3: …`` for a table's entry, ``ent_decay_steps[0] = …`` for a
        tuple's item), or None where every number in it is in the range."""
        if value is None or isinstance(value, (bool, str)):
            return None  # None: the field's own default; the others are not numbers
        if isinstance(value, Mapping):
            for key, item in value.items():
                found = self.problem(f"{name}.{key}", item)
                if found:
                    return found
            return None
        if isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                found = self.problem(f"{name}[{i}]", item)
                if found:
                    return found
            return None
        if isinstance(value, (int, float)) and not self.holds(value):
            return f"{name} = {value}: must be {self.text}" + (f" ({self.why})" if self.why else "")
        return None


_RANGES: dict[type, dict[str, Range]] = {}


def field_ranges(settings_type: type) -> dict[str, Range]:
    """Field name → its :class:`Range`, for the fields of a settings dataclass that declare one."""
    if settings_type not in _RANGES:
        hints = typing.get_type_hints(settings_type, include_extras=True)
        found: dict[str, Range] = {}
        for f in fields(settings_type):
            hint = hints[f.name]
            if typing.get_origin(hint) is typing.Annotated:
                marks = [m for m in hint.__metadata__ if isinstance(m, Range)]
                if marks:
                    found[f.name] = marks[0]
        _RANGES[settings_type] = found
    return _RANGES[settings_type]


def check_ranges(settings: Any) -> None:
    """Raise ``ValueError`` for the first field of ``settings`` outside its declared range: what
    every settings dataclass's ``__post_init__`` calls after ``base.check_choices``."""
    for name, valid in field_ranges(type(settings)).items():
        problem = valid.problem(name, getattr(settings, name))
        if problem:
            raise ValueError(problem)

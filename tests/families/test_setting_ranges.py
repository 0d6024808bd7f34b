"""Every numeric setting of every family declares its valid range beside its field (a
``Range`` in its annotation, ``families/ranges.py``), and the registry refuses a value just
outside it at load: one line, exit 2, through the CLI (issue 30 part 1)."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any

import pytest

from tactile_rl.cli import main
from tactile_rl.families import FAMILY_NAMES, get_family
from tactile_rl.families.ranges import Range, field_ranges
from tactile_rl.runner.synthetic import SyntheticSettings
from tactile_rl.specs import settings_from_json

SYNTHETIC_MODULE = "synthetic=tactile_rl.runner.synthetic"
TASKS = {"contour": "bag", "tactile": "Egg", "curricula": "chain", "synthetic": "work"}


def settings_types() -> dict[str, type]:
    types_ = {name: get_family(name).settings_type for name in FAMILY_NAMES}
    return {**types_, "synthetic": SyntheticSettings}


def _number_kind(hint: Any) -> type | None:
    """int or float where ``hint`` holds numbers: the number itself, or Optional, a table's
    values or a tuple's items of one; None for anything else (bool, str, Literal …)."""
    if hint in (int, float):
        return hint
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        kinds = {_number_kind(a) for a in args if a is not type(None)}
        return kinds.pop() if len(kinds) == 1 else None
    if origin is dict:
        return _number_kind(args[1])
    if origin in (tuple, list):
        kinds = {_number_kind(a) for a in args if a is not Ellipsis}
        return kinds.pop() if len(kinds) == 1 else None
    return None


def numeric_fields() -> list[tuple[str, str, type]]:
    """(family, field, int | float) for every numeric field of every family's settings."""
    out = []
    for family, settings_type in settings_types().items():
        hints = typing.get_type_hints(settings_type)
        for f in dataclasses.fields(settings_type):
            kind = _number_kind(hints[f.name])
            if kind is not None:
                out.append((family, f.name, kind))
    return out


def values_just_outside(valid: Range, kind: type) -> list[float]:
    """The nearest values outside each bound, and for floats NaN and ±inf."""
    if kind is int:
        bad: list[float] = [int(b) for b in (
            None if valid.ge is None else valid.ge - 1, valid.gt, None if valid.le is None else valid.le + 1, valid.lt)
            if b is not None]
        return bad
    bad = [float(b) for b in (None if valid.ge is None else math.nextafter(valid.ge, -math.inf), valid.gt,
                              None if valid.le is None else math.nextafter(valid.le, math.inf), valid.lt)
           if b is not None]
    return [*bad, math.nan, math.inf, -math.inf]


def _toml(value: float) -> str:
    return repr(value) if isinstance(value, float) else str(value)  # nan, inf, -inf, 5e-324 are TOML too


def _setting(family: str, name: str, value: float) -> str:
    """``name = value`` in an inline table, as the registry would hold it: a table setting
    (per-phase values) gets the value in its first entry, a tuple in its first item."""
    default = getattr(settings_types()[family](), name)
    if isinstance(default, dict):
        return f"{name} = {{ {next(iter(default))} = {_toml(value)} }}"
    if isinstance(default, tuple):
        return f"{name} = [{', '.join([_toml(value), *map(str, default[1:])])}]"
    return f"{name} = {_toml(value)}"


def registry(tmp_path: Path, family: str, setting: str = "") -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(f'schema = 1\nbudgets = ["tiny"]\n[families.{family}.budgets.tiny]\n\n'
                    f'[[experiments]]\nid = "X"\nfamily = "{family}"\ntasks = ["{TASKS[family]}"]\n'
                    f"settings = {{ {setting} }}\n")
    return path


CASES = [(family, name, value) for family, name, kind in numeric_fields()
         for value in values_just_outside(field_ranges(settings_types()[family])[name], kind)
         if name in field_ranges(settings_types()[family])]


def test_every_numeric_setting_of_every_family_declares_its_range() -> None:
    fields = numeric_fields()
    assert {f for f, _, _ in fields} == {*FAMILY_NAMES, "synthetic"} and len(fields) > 60
    missing = [f"{family}.{name}" for family, name, _ in fields if name not in field_ranges(settings_types()[family])]
    assert not missing, f"numeric settings without a Range: {missing}"


@pytest.mark.parametrize(("family", "name", "value"), CASES, ids=[f"{f}.{n}={v!r}" for f, n, v in CASES])
def test_a_value_just_outside_a_settings_range_is_refused_at_load(
        family: str, name: str, value: float, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("TRL_FAMILY_MODULES", SYNTHETIC_MODULE)
    path = registry(tmp_path, family, _setting(family, name, value))
    code = main(["--experiments", str(path), "--db", f"sqlite:///{tmp_path / 'results.db'}", "list"])
    out, err = capsys.readouterr()
    assert code == 2, out
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: experiments[0] (id 'X').settings: {name}")
    assert "must be" in err and not out
    assert not (tmp_path / "results.db").exists()


@pytest.mark.parametrize("family", [*FAMILY_NAMES, "synthetic"])
def test_the_defaults_load(family: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("TRL_FAMILY_MODULES", SYNTHETIC_MODULE)
    code = main(["--experiments", str(registry(tmp_path, family)), "list"])
    assert code == 0, capsys.readouterr().err


def test_the_issue_s_values_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The values issue 30 found accepted: contour alpha −0.5 (ran to done) and inf,
    classifier_samples −5, tactile lr_actor nan, curricula learning_rate −0.001."""
    for family, setting, message in [
        ("contour", "alpha = -0.5", "alpha = -0.5: must be in [0, 1]"),
        ("contour", "alpha = inf", "alpha = inf: must be in [0, 1]"),
        ("contour", "classifier_samples = -5", "classifier_samples = -5: must be at least 10"),
        ("tactile", "lr_actor = nan", "lr_actor = nan: must be > 0"),
        ("curricula", "learning_rate = { reach = -0.001 }", "learning_rate.reach = -0.001: must be > 0"),
    ]:
        code = main(["--experiments", str(registry(tmp_path, family, setting)), "list"])
        err = capsys.readouterr().err
        assert code == 2 and err.endswith(f".settings: {message}\n") and err.count("\n") == 1, err


def test_settings_rebuilt_from_a_stored_run_are_checked_by_the_same_ranges() -> None:
    with pytest.raises(ValueError, match=r"^alpha = -0.5: must be in \[0, 1\]$"):
        settings_from_json("contour", {"alpha": -0.5})
    with pytest.raises(ValueError, match=r"^target_kl.grasp = nan: must be > 0 \(SB3 stops"):
        settings_from_json("curricula", {"target_kl": {"reach": 0.05, "reach_hold": 0.15, "grasp": math.nan,
                                                       "pick_place": 0.15}})
    with pytest.raises(ValueError, match=r"^ent_decay_steps\[1\] = -2: must be ≥ 0$"):
        settings_from_json("curricula", {"ent_decay_steps": [0, -2]})
    assert settings_from_json("contour", {"classifier_lr": None}).classifier_lr is None  # None: the default


def test_range_texts_and_bounds() -> None:
    assert [Range(ge=1).text, Range(ge=0).text, Range(gt=0).text, Range(ge=0, le=1).text, Range(gt=0, lt=1).text,
            Range().text, Range(le=3).text] == ["at least 1", "≥ 0", "> 0", "in [0, 1]", "in (0, 1)",
                                                "a finite number", "at most 3"]
    unit = Range(ge=0, le=1)
    assert unit.holds(0) and unit.holds(1) and not unit.holds(math.nextafter(1, 2)) and not unit.holds(math.nan)
    assert Range(gt=0).holds(5e-324) and not Range(gt=0).holds(0.0) and not Range().holds(-math.inf)

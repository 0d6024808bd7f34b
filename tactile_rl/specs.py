"""The experiment registry: load and validate ``experiments.toml``, expand ids into run keys.

The file format and the order in which settings resolve are documented at the top of
``tactile_rl/experiments.toml``. Every problem is a :class:`SpecError` whose message
names the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tactile_rl.errors import SpecError
from tactile_rl.families import get_family, known_families
from tactile_rl.families.base import DEFAULT_BUDGETS, SAFE_NAME, as_settings
from tactile_rl.families.ranges import field_ranges

PACKAGED_REGISTRY = Path(__file__).with_name("experiments.toml")

_EXPERIMENT_KEYS = {"id", "family", "title", "tasks", "settings", "budgets", "needs", "in_group", "groups"}
_FAMILY_KEYS = {"title", "paper", "budgets"}
_TOP_KEYS = {"schema", "budgets", "families", "experiments"}
RESERVED_IDS = {"_cache"}
"""Names the runs folder uses itself (``<runs>/_cache`` is shared between runs)."""
NAME_LIMITS = {"id": ("runs.experiment", 64), "task": ("runs.task", 64), "budget": ("runs.budget", 16)}
"""The longest experiment id, task and budget the store holds: its columns' lengths
(``store/models.py``; SQLite ignores them, PostgreSQL refuses a longer value at insert — a test
keeps the two equal). Each name is also a folder name, far below a file system's 255 bytes."""


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of the registry, before expansion into runs."""

    id: str
    family: str
    title: str
    tasks: tuple[str, ...]
    settings: Mapping[str, Any]
    """Experiment-wide overrides."""
    budget_settings: Mapping[str, Mapping[str, Any]]
    """Per-budget overrides of this experiment."""
    needs: tuple[str, ...] = ()
    """Experiments whose run with the same task, seed and budget must be done before a run
    of this one starts (``needs = "E4"`` in the registry); their final checkpoints reach the
    run as ``Job.needs``."""
    in_group: bool = True
    """Whether the family's group name (``trl run tactile``) includes this experiment;
    ``in_group = false`` in the registry leaves it to be named by its id (long one-off
    measurements that would otherwise ride along with every run of the family)."""
    groups: tuple[str, ...] = ()
    """Named groups the experiment also belongs to (``groups = ["phase1"]``): ``trl run phase1``
    runs every experiment that lists it, whatever ``in_group`` says."""


@dataclass(frozen=True)
class FamilySpec:
    name: str
    title: str
    paper: str
    budgets: Mapping[str, Mapping[str, Any]]
    """Per-budget settings; a budget's ``tasks`` table holds per-task overrides."""


@dataclass(frozen=True)
class RunKey:
    """What identifies a run: the store's unique key."""

    experiment: str
    family: str
    task: str
    seed: int
    budget: str
    settings: Mapping[str, Any]
    """Resolved settings, JSON-ready."""
    needs: tuple[RunKey, ...] = ()
    """The runs this one needs (the registry's ``needs``, same task, seed and budget)."""
    overrides: tuple[str, ...] = dataclasses.field(default=(), compare=False)
    """The settings the command's ``--set`` gave another value than the registry's (a table's
    entry as ``timesteps.reach``), sorted: stored beside the run (``runs.overrides``) for
    ``trl show``. Not part of the key: the settings themselves are."""

    @property
    def neutral_settings(self) -> Mapping[str, Any]:
        """The family's fields that stay out of the hash at these values (:func:`hash_neutral`)."""
        return hash_neutral(self.family)

    @property
    def settings_hash(self) -> str:
        return settings_hash(self.settings, self.neutral_settings)


@dataclass(frozen=True)
class Registry:
    path: Path
    families: Mapping[str, FamilySpec]
    experiments: Mapping[str, ExperimentSpec]
    budgets: tuple[str, ...] = DEFAULT_BUDGETS
    """The budgets the registry declares (its top-level ``budgets = [...]``), in order:
    ``--budget`` takes one of them, reports list them in this order."""

    # ---------------------------------------------------------------- queries
    def groups(self) -> dict[str, list[str]]:
        """Group name → experiment ids; every family is a group of its experiments (those with
        ``in_group = false`` left out), and each name an experiment's ``groups`` lists is a
        group of the experiments that list it."""
        out: dict[str, list[str]] = {name: [] for name in self.families}
        for exp in self.experiments.values():
            if exp.in_group:
                out.setdefault(exp.family, []).append(exp.id)
            for group in exp.groups:
                out.setdefault(group, []).append(exp.id)
        return out

    def check_budget(self, budget: str) -> None:
        """:class:`SpecError` unless ``budget`` is one the registry declares."""
        if budget not in self.budgets:
            raise SpecError(f"unknown budget {budget!r}; choose from: {', '.join(self.budgets)}")

    def resolve_ids(self, ids: Iterable[str]) -> list[ExperimentSpec]:
        """Experiment ids and group names → experiment specs, in registry order, no repeats."""
        groups = self.groups()
        wanted: list[str] = []
        for name in ids:
            if name in self.experiments:
                members = [name]
            elif name in groups:
                members = groups[name]
            elif not self.experiments:
                raise SpecError(f"unknown experiment or group {name!r}: the registry {self.path} holds no experiments; "
                                "add [[experiments]] to it, or give another with --experiments (TRL_EXPERIMENTS)")
            else:
                choices = ", ".join([*(g for g, members in groups.items() if members), *self.experiments])
                raise SpecError(f"unknown experiment or group {name!r}; choose from: {choices}")
            wanted.extend(m for m in members if m not in wanted)
        return [self.experiments[i] for i in wanted]

    def resolve_settings(self, exp: ExperimentSpec, task: str, budget: str,
                         overrides: Mapping[str, Any] | None = None) -> Any:
        """The family's settings dataclass instance for this experiment, task and budget.

        Layers, each over the one before: the family's budget, its per-task values, the
        experiment's settings, its per-budget settings, and last ``overrides`` (the command's
        ``--set``, :func:`override_layer`)."""
        self.check_budget(budget)
        family_budget = dict(self.families[exp.family].budgets.get(budget, {}))
        per_task = family_budget.pop("tasks", {})
        merged: dict[str, Any] = {}
        layers = (family_budget, per_task.get(task, {}), exp.settings, exp.budget_settings.get(budget, {}),
                  overrides or {})
        for layer in layers:
            for key, value in layer.items():
                if isinstance(value, dict) and isinstance(merged.get(key), dict):
                    value = {**merged[key], **value}
                merged[key] = value
        settings_type = get_family(exp.family).settings_type
        defaults = settings_type()
        for key, value in merged.items():
            # A table setting (per-phase values) overrides the default entry by entry.
            default = getattr(defaults, key, None)
            if isinstance(value, dict) and isinstance(default, dict):
                merged[key] = {**default, **value}
        return as_settings(merged, settings_type)

    def expand(
        self,
        ids: Iterable[str],
        seeds: Sequence[int],
        budget: str,
        tasks: Sequence[str] | None = None,
        overrides: Sequence[SettingOverride] = (),
    ) -> list[RunKey]:
        """Run keys for every (experiment, task, seed) the request names.

        ``tasks`` filters each experiment's tasks; a task that no requested experiment has
        is an error. ``overrides`` (``--set``, :func:`parse_overrides`) apply to every
        experiment the request names, checked as the registry's settings are
        (:func:`override_layer`); a run they need keeps the registry's settings unless the
        request names its experiment too. A :class:`SpecError` on the first fault.
        """
        self.check_budget(budget)
        if not seeds:
            raise SpecError("no seeds requested; use --seeds N (N ≥ 1) or --seed S")
        if any(s < 0 for s in seeds):
            raise SpecError(f"seeds must be non-negative integers, got {list(seeds)}")
        specs = self.resolve_ids(ids)
        if tasks:
            known = {t for exp in specs for t in exp.tasks}
            unknown = [t for t in tasks if t not in known]
            if unknown:
                raise SpecError(
                    f"unknown task {unknown[0]!r} for {', '.join(e.id for e in specs)}; "
                    f"choose from: {', '.join(sorted(known))}"
                )
        layers = {exp.id: override_layer(exp, overrides) for exp in specs} if overrides else {}
        for exp in specs if overrides else ():
            for task in exp.tasks:
                if not tasks or task in tasks:
                    self._check_overridden(exp, task, budget, layers, overrides)
        keys: list[RunKey] = []
        for exp in specs:
            for task in exp.tasks:
                if tasks and task not in tasks:
                    continue
                for seed in seeds:
                    keys.append(self.run_key(exp, task, int(seed), budget, layers))
        return keys

    def run_key(self, exp: ExperimentSpec, task: str, seed: int, budget: str,
                overrides: Mapping[str, Mapping[str, Any]] | None = None) -> RunKey:
        """The run key of one experiment, task, seed and budget, with the keys it needs.
        ``overrides``: experiment id → its ``--set`` layer (:func:`override_layer`), for this
        experiment and the ones it needs."""
        layer = (overrides or {}).get(exp.id)
        plain = settings_to_json(self.resolve_settings(exp, task, budget, layer))
        changed: tuple[str, ...] = ()
        if layer:
            base = settings_to_json(self.resolve_settings(exp, task, budget))
            changed = tuple(sorted(name for name in _layer_names(layer)
                                   if setting_at(plain, name) != setting_at(base, name)))
        needs = tuple(self.run_key(self.experiments[n], task, seed, budget, overrides) for n in exp.needs)
        return RunKey(exp.id, exp.family, task, seed, budget, plain, needs, changed)

    def _check_overridden(self, exp: ExperimentSpec, task: str, budget: str,
                          layers: Mapping[str, Mapping[str, Any]], overrides: Sequence[SettingOverride]) -> None:
        """The settings with ``--set`` built and checked as the registry checks its own at load
        (:func:`_check_every_settings`: the dataclass's rules across fields, ``check_task``,
        ``check_needs``): a :class:`SpecError` naming the overrides and the experiment."""
        family = get_family(exp.family)
        check_task = getattr(family, "check_task", None)
        check_needs = getattr(family, "check_needs", None)
        try:
            settings = self.resolve_settings(exp, task, budget, layers.get(exp.id))
            if check_task is not None:
                check_task(task, settings)
            if check_needs is not None and exp.needs:
                needed = {name: self.resolve_settings(self.experiments[name], task, budget, layers.get(name))
                          for name in exp.needs}
                check_needs(task, settings, needed)
        except (TypeError, ValueError) as exc:
            given = " ".join(f"--set {o.text}" for o in overrides)
            raise SpecError(f"{given}: experiment {exp.id!r}, budget {budget}, task {task}: {exc}") from None


# -------------------------------------------------------------------- --set
@dataclass(frozen=True)
class SettingOverride:
    """One ``--set KEY=VALUE`` of a command, as given; its value is read per family
    (:func:`override_layer`), since a bare word is a string only where the field is one."""

    key: str
    """A setting's name, or ``name.entry`` for one entry of a table setting (``timesteps.reach``)."""
    raw: str
    """The value as typed: a TOML value (``0.0005``, ``64``, ``"pooled"``, ``[1, 2]``,
    ``{reach = 1000}``), or a bare word where the field takes a string."""

    @property
    def text(self) -> str:
        return f"{self.key}={self.raw}"

    @property
    def field(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def entry(self) -> str | None:
        return self.key.split(".", 1)[1] if "." in self.key else None


def parse_overrides(texts: Sequence[str]) -> tuple[SettingOverride, ...]:
    """``--set`` arguments → overrides; a :class:`SpecError` for one that is not ``KEY=VALUE``
    or a setting given twice (a table whole and one of its entries count as twice)."""
    found: list[SettingOverride] = []
    for text in texts:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not key or key.count(".") > 1 or not all(key.split(".")):
            raise SpecError(f"--set {text}: expected KEY=VALUE, a setting's name and its value "
                            "(e.g. --set lr_actor=0.0005, --set timesteps.reach=1000)")
        new = SettingOverride(key, raw.strip())
        for old in found:
            if old.key == new.key or (old.field == new.field and None in (old.entry, new.entry)):
                raise SpecError(f"--set {old.text} and --set {new.text} both set {new.field}; give each setting once")
        found.append(new)
    return tuple(found)


def override_layer(exp: ExperimentSpec, overrides: Sequence[SettingOverride]) -> dict[str, Any]:
    """The settings layer of ``overrides`` for ``exp``'s family (``{"hidden": 64, "timesteps":
    {"reach": 1000}}``), each value checked as :func:`_check_settings` checks the registry's:
    a known setting (or entry of a table setting), of its field's type, one of its choices,
    inside its declared range (``families/ranges.py``). A :class:`SpecError` on the first
    fault, one line naming the setting, what it takes and the experiment."""
    settings_type = get_family(exp.family).settings_type
    hints = typing.get_type_hints(settings_type)
    ranges = field_ranges(settings_type)
    defaults = settings_type()
    layer: dict[str, Any] = {}
    for o in overrides:
        def refuse(problem: str, o: SettingOverride = o) -> SpecError:
            return SpecError(f"--set {o.text}: {problem} (experiment {exp.id}, family {exp.family})")

        names = sorted(f.name for f in dataclasses.fields(settings_type))
        if o.field not in names:
            raise refuse(f"no setting {o.field!r}; the family's settings: {', '.join(names)}")
        default = getattr(defaults, o.field)
        hint = hints[o.field]
        if o.entry is not None:
            if not isinstance(default, dict):
                raise refuse(f"{o.field} is not a table; set it whole: --set {o.field}=VALUE")
            if o.entry not in default:
                raise refuse(f"{o.field} has no entry {o.entry!r}; its entries: {', '.join(default)}")
            hint = typing.get_args(hint)[1] if typing.get_args(hint) else Any
        value = _override_value(o.raw, hint)
        if not _matches(value, hint):
            choices = _choices(hint)
            takes = (f"one of {', '.join(map(repr, choices))}" if choices
                     else f"{_type_name(hint)} (a TOML value)")
            raise refuse(f"{o.key} takes {takes}, not {value!r}")
        if o.entry is None and isinstance(value, dict) and isinstance(default, dict):
            unknown = [k for k in value if k not in default]
            if unknown:
                raise refuse(f"{o.field} has no entry {unknown[0]!r}; its entries: {', '.join(default)}")
        valid = ranges.get(o.field)
        problem = valid.problem(o.key, value) if valid is not None else None
        if problem:
            raise refuse(problem)
        if o.entry is None:
            layer[o.field] = value
        else:
            layer.setdefault(o.field, {})[o.entry] = value
    return layer


def _override_value(raw: str, hint: Any) -> Any:
    """``raw`` read as a TOML value; where that fails or does not fit ``hint`` and the field
    takes a string (``str``, or a ``Literal`` of strings), the bare word itself
    (``--set replay=pooled``)."""
    try:
        document = tomllib.loads(f"value = {raw}")
        parsed, ok = document["value"], len(document) == 1
    except tomllib.TOMLDecodeError:
        parsed, ok = raw, False
    if ok and _matches(parsed, hint):
        return parsed
    return raw if _matches(raw, hint) or not ok else parsed


def _choices(hint: Any) -> tuple[Any, ...]:
    """The values of the ``Literal``s in ``hint`` (through unions), None left out."""
    if typing.get_origin(hint) is typing.Literal:
        return tuple(a for a in typing.get_args(hint) if a is not None)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return tuple(c for a in typing.get_args(hint) for c in _choices(a))
    return ()


def _layer_names(layer: Mapping[str, Any]) -> list[str]:
    """The names an override layer sets: a field, or ``field.entry`` for a table's entries."""
    return [f"{k}.{e}" if isinstance(v, dict) else k
            for k, v in layer.items() for e in (v if isinstance(v, dict) else [None])]


def setting_at(settings: Mapping[str, Any], name: str) -> Any:
    """The value of ``name`` (a setting, or ``setting.entry`` of a table setting) in JSON-ready
    settings (a run's stored settings)."""
    field, _, entry = name.partition(".")
    value = settings.get(field)
    return value.get(entry) if entry and isinstance(value, dict) else value


# -------------------------------------------------------------------- helpers
def settings_to_json(settings: Any) -> dict[str, Any]:
    """A settings dataclass → a JSON-ready dict (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(settings)))


def settings_hash(settings: Mapping[str, Any], neutral: Mapping[str, Any] | None = None) -> str:
    """Stable 12-hex-digit hash of resolved settings (key order does not matter).

    ``neutral``: fields a family added after runs were stored, each with the value that
    reproduces the behaviour before it existed (the settings type's ``HASH_NEUTRAL``); a
    field at that value is left out of the hash, so adding it keeps every stored run's key.
    A field at another value is hashed as any other.
    """
    if neutral:
        settings = {k: v for k, v in settings.items() if not (k in neutral and v == neutral[k])}
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def hash_neutral(family: str) -> Mapping[str, Any]:
    """The family's ``HASH_NEUTRAL`` fields (:func:`settings_hash`); none for a family
    whose settings type declares none, or an unknown one."""
    try:
        settings_type = get_family(family).settings_type
    except KeyError:
        return {}
    return getattr(settings_type, "HASH_NEUTRAL", {})


def settings_from_json(family: str, settings: Mapping[str, Any]) -> Any:
    """Rebuild a family's settings dataclass from the JSON stored with a run: checked as the
    registry checks it (its ``__post_init__``: choices, each number's declared range, the rules
    across fields), a ``ValueError`` naming the first fault."""
    return as_settings(dict(settings), get_family(family).settings_type)


def default_registry_path(explicit: str | Path | None) -> Path:
    """``--experiments`` / ``TRL_EXPERIMENTS``, else ``./experiments.toml``, else the packaged copy."""
    if explicit:
        return Path(explicit)
    local = Path("experiments.toml")
    return local if local.is_file() else PACKAGED_REGISTRY


def load_registry(path: str | Path) -> Registry:
    """Read and validate a registry file; :class:`SpecError` on the first problem found.

    In order: the TOML and its top level, the budgets, the families' tables
    (:func:`_family_spec`), each experiment (:func:`_experiment_spec`), the ``needs`` and the
    group names across them, then every settings object built once
    (:func:`_check_every_settings`)."""
    path = Path(path)
    data = _read_toml(path)
    where = str(path)
    _check_keys(data, _TOP_KEYS, where, "top level")
    if data.get("schema", 1) != 1:
        raise SpecError(f"{where}: schema = {data.get('schema')!r}; this version of trl reads schema 1")
    budgets = _check_budget_names(data.get("budgets", list(DEFAULT_BUDGETS)), where)

    raw_families = data.get("families", {})
    if not isinstance(raw_families, dict):
        raise SpecError(f"{where}: 'families' must be a table of family names")
    families = {name: _family_spec(name, raw, budgets, where) for name, raw in raw_families.items()}

    experiments: dict[str, ExperimentSpec] = {}
    raw_exps = data.get("experiments", [])
    if not isinstance(raw_exps, list):
        raise SpecError(f"{where}: 'experiments' must be an array of tables ([[experiments]])")
    for i, raw in enumerate(raw_exps):
        exp = _experiment_spec(i, raw, experiments, families, budgets, where)
        experiments[exp.id] = exp
    _check_needs(experiments, where)
    clash = sorted({g for e in experiments.values() for g in e.groups} & set(experiments))
    if clash:
        raise SpecError(f"{where}: group {clash[0]!r} is also an experiment id; rename the group or the experiment")
    registry = Registry(path=path, families=families, experiments=experiments, budgets=budgets)
    _check_every_settings(registry, where)
    return registry


def _read_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise SpecError(f"{path}: registry file not found; pass --experiments PATH or set TRL_EXPERIMENTS")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None


def _family_spec(name: str, raw: Any, budgets: tuple[str, ...], where: str) -> FamilySpec:
    """``[families.<name>]``: a known family, its keys, its budget tables."""
    ctx = f"families.{name}"
    if name not in known_families():
        raise SpecError(f"{where}: [{ctx}]: unknown family {name!r}; expected one of {', '.join(known_families())}")
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: [{ctx}] must be a table")
    _check_keys(raw, _FAMILY_KEYS, where, f"[{ctx}]")
    family_budgets = raw.get("budgets", {})
    _check_budget_tables(family_budgets, budgets, where, f"{ctx}.budgets", name, allow_tasks=True)
    return FamilySpec(
        name=name,
        title=_typed(raw.get("title", name), str, where, f"{ctx}.title"),
        paper=_typed(raw.get("paper", ""), str, where, f"{ctx}.paper"),
        budgets=family_budgets,
    )


def _experiment_spec(i: int, raw: Any, experiments: Mapping[str, ExperimentSpec],
                     families: Mapping[str, FamilySpec], budgets: tuple[str, ...], where: str) -> ExperimentSpec:
    """The ``i``-th ``[[experiments]]`` entry, checked against the families and the
    experiments before it: id, family, tasks, settings, budget tables, ``needs``."""
    ctx = f"experiments[{i}]"
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: {ctx} must be a table")
    _check_keys(raw, _EXPERIMENT_KEYS, where, ctx)
    for required in ("id", "family", "tasks"):
        if required not in raw:
            raise SpecError(f"{where}: {ctx}: missing key {required!r}")
    exp_id = _safe_name(_typed(raw["id"], str, where, f"{ctx}.id"), where, f"{ctx}.id", "id")
    ctx = f"experiments[{i}] (id {exp_id!r})"
    if exp_id in experiments:
        raise SpecError(f"{where}: {ctx}: duplicate experiment id {exp_id!r}")
    if exp_id in known_families():
        raise SpecError(f"{where}: {ctx}: id {exp_id!r} clashes with a family (group) name")
    family = _typed(raw["family"], str, where, f"{ctx}.family")
    if family not in known_families():
        raise SpecError(f"{where}: {ctx}.family: unknown family {family!r}; expected one of {', '.join(known_families())}")
    if family not in families:
        raise SpecError(f"{where}: {ctx}.family: family {family!r} has no [families.{family}] table")
    tasks = raw["tasks"]
    if not (isinstance(tasks, list) and tasks and all(isinstance(t, str) for t in tasks)):
        raise SpecError(f"{where}: {ctx}.tasks: expected a non-empty list of strings, got {tasks!r}")
    known_tasks = get_family(family).tasks
    for t in tasks:
        _safe_name(t, where, f"{ctx}.tasks", "task")
        if known_tasks and t not in known_tasks:
            raise SpecError(f"{where}: {ctx}.tasks: unknown task {t!r} for family {family}; expected one of {', '.join(known_tasks)}")
    settings = raw.get("settings", {})
    if not isinstance(settings, dict):
        raise SpecError(f"{where}: {ctx}.settings: expected a table")
    _check_settings(settings, family, where, f"{ctx}.settings")
    budget_settings = raw.get("budgets", {})
    _check_budget_tables(budget_settings, budgets, where, f"{ctx}.budgets", family, allow_tasks=False)
    missing = [b for b in budgets if b not in families[family].budgets and b not in budget_settings]
    if missing:
        raise SpecError(
            f"{where}: {ctx}: no settings for budget {missing[0]!r}; add [families.{family}.budgets.{missing[0]}] "
            f"or a budgets.{missing[0]} table to the experiment (budgets: {', '.join(budgets)})"
        )
    needs = raw.get("needs", [])
    needs = [needs] if isinstance(needs, str) else needs
    if not (isinstance(needs, list) and all(isinstance(n, str) for n in needs)):
        raise SpecError(f"{where}: {ctx}.needs: expected an experiment id or a list of them, got {needs!r}")
    return ExperimentSpec(
        id=exp_id,
        family=family,
        title=_typed(raw.get("title", exp_id), str, where, f"{ctx}.title"),
        tasks=tuple(tasks),
        settings=settings,
        budget_settings=budget_settings,
        needs=tuple(needs),
        in_group=_typed(raw.get("in_group", True), bool, where, f"{ctx}.in_group"),
        groups=_groups(raw.get("groups", []), experiments, where, ctx),
    )


def _check_every_settings(registry: Registry, where: str) -> None:
    """Build every (experiment, task, budget)'s settings once, and check them against the task
    (``Family.check_task``) and against the settings of the runs they need
    (``Family.check_needs``), so that a bad combination fails at load, not at run."""
    for exp in registry.experiments.values():
        check_task = getattr(get_family(exp.family), "check_task", None)
        check_needs = getattr(get_family(exp.family), "check_needs", None)
        for budget in registry.budgets:
            for task in exp.tasks:
                try:
                    settings = registry.resolve_settings(exp, task, budget)
                    if check_task is not None:  # settings that cannot serve this task (curricula's phases)
                        check_task(task, settings)
                    if check_needs is not None and exp.needs:  # a run the needed runs cannot serve
                        needed = {name: registry.resolve_settings(registry.experiments[name], task, budget)
                                  for name in exp.needs}
                        check_needs(task, settings, needed)
                except (TypeError, ValueError) as exc:
                    # The settings dataclass's own checks (__post_init__) speak for themselves.
                    raise SpecError(f"{where}: experiment {exp.id!r}, budget {budget}, task {task}: {exc}") from None


def _check_needs(experiments: Mapping[str, ExperimentSpec], where: str) -> None:
    """Every ``needs`` names a known experiment that has each of the dependant's tasks, and
    no experiment needs itself through a chain."""
    for exp in experiments.values():
        for name in exp.needs:
            if name not in experiments:
                raise SpecError(
                    f"{where}: experiment {exp.id!r}: needs unknown experiment {name!r}; "
                    f"expected one of {', '.join(e for e in experiments if e != exp.id)}"
                )
            missing = [t for t in exp.tasks if t not in experiments[name].tasks]
            if missing:
                raise SpecError(
                    f"{where}: experiment {exp.id!r}: needs {name!r}, which has no task "
                    f"{missing[0]!r} (its tasks: {', '.join(experiments[name].tasks)}); a "
                    "dependency must have every task of the experiment that needs it"
                )
    state: dict[str, int] = {}  # 1: on the current path, 2: checked

    def visit(name: str, path: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            cycle = path[path.index(name):] + [name]
            raise SpecError(f"{where}: experiment {name!r}: dependency cycle {' → '.join(cycle)}; "
                            "remove one of these needs")
        state[name] = 1
        for needed in experiments[name].needs:
            visit(needed, [*path, name])
        state[name] = 2

    for name in experiments:
        visit(name, [])


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str, ctx: str) -> None:
    for key in table:
        if key not in allowed:
            raise SpecError(f"{where}: {ctx}: unknown key {key!r}; expected one of {', '.join(sorted(allowed))}")


def _safe_name(name: str, where: str, ctx: str, kind: str | None = None) -> str:
    """Ids and tasks become folder names under the runs folder: allow only safe ones; and the
    store's columns hold ids, tasks and budgets of a limited length (``kind``: :data:`NAME_LIMITS`)."""
    if kind is not None:
        column, limit = NAME_LIMITS[kind]
        if len(name) > limit:
            shown = repr(name) if len(name) <= 40 else repr(name[:40]) + "…"
            raise SpecError(f"{where}: {ctx}: {shown} is {len(name):,} characters long; the store holds "
                            f"{kind}s of at most {limit} ({column}): choose a shorter one")
    if not SAFE_NAME.fullmatch(name) or name in RESERVED_IDS:
        raise SpecError(
            f"{where}: {ctx}: {name!r} is not a valid name; use letters, digits, '_', '-' and '.', "
            f"not starting with '.'" + (f" ({name} is reserved)" if name in RESERVED_IDS else "")
        )
    return name


def _typed(value: Any, kind: type, where: str, ctx: str) -> Any:
    if not isinstance(value, kind):
        raise SpecError(f"{where}: {ctx}: expected {kind.__name__}, got {type(value).__name__} {value!r}")
    return value


def _check_budget_names(names: Any, where: str) -> tuple[str, ...]:
    """The top-level ``budgets = ["tiny", "small", "paper"]``: a non-empty list of distinct
    safe names (a budget is part of every run's folder name), in the order reports use."""
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise SpecError(f"{where}: budgets: expected a non-empty list of budget names in order, "
                        f"e.g. {list(DEFAULT_BUDGETS)}, got {names!r}")
    for n in names:
        _safe_name(n, where, "budgets", "budget")
    repeated = [n for i, n in enumerate(names) if n in names[:i]]
    if repeated:
        raise SpecError(f"{where}: budgets: {repeated[0]!r} is listed twice; list each budget once")
    return tuple(names)


def _check_budget_tables(
    tables: Any, budgets: Sequence[str], where: str, ctx: str, family: str, *, allow_tasks: bool
) -> None:
    if not isinstance(tables, dict):
        raise SpecError(f"{where}: {ctx}: expected a table of budgets ({', '.join(budgets)})")
    for budget, table in tables.items():
        if budget not in budgets:
            raise SpecError(f"{where}: {ctx}.{budget}: unknown budget {budget!r}; expected one of {', '.join(budgets)} "
                            "(the registry's top-level budgets)")
        if not isinstance(table, dict):
            raise SpecError(f"{where}: {ctx}.{budget}: expected a table of settings")
        body = dict(table)
        per_task = body.pop("tasks", None) if allow_tasks else None
        _check_settings(body, family, where, f"{ctx}.{budget}")
        if per_task is not None:
            if not isinstance(per_task, dict):
                raise SpecError(f"{where}: {ctx}.{budget}.tasks: expected a table of task names")
            known = get_family(family).tasks
            for task, overrides in per_task.items():
                if known and task not in known:
                    raise SpecError(f"{where}: {ctx}.{budget}.tasks.{task}: unknown task; expected one of {', '.join(known)}")
                if not isinstance(overrides, dict):
                    raise SpecError(f"{where}: {ctx}.{budget}.tasks.{task}: expected a table of settings")
                _check_settings(overrides, family, where, f"{ctx}.{budget}.tasks.{task}")


def _check_settings(settings: Mapping[str, Any], family: str, where: str, ctx: str) -> None:
    settings_type = get_family(family).settings_type
    hints = typing.get_type_hints(settings_type)
    fields = {f.name for f in dataclasses.fields(settings_type)}
    ranges = field_ranges(settings_type)
    defaults = settings_type()
    for key, value in settings.items():
        if key not in fields:
            raise SpecError(
                f"{where}: {ctx}: unknown setting {key!r} for family {family}; expected one of {', '.join(sorted(fields))}"
            )
        default = getattr(defaults, key)
        if isinstance(value, dict) and isinstance(default, dict):
            # A table setting merges into its default entry by entry: a misspelt entry
            # would otherwise be carried along silently and never read.
            unknown = [k for k in value if k not in default]
            if unknown:
                raise SpecError(
                    f"{where}: {ctx}.{key}: unknown entry {unknown[0]!r}; expected one of {', '.join(default)}"
                )
        if not _matches(value, hints[key]):
            raise SpecError(
                f"{where}: {ctx}.{key}: expected {_type_name(hints[key])}, got {type(value).__name__} {value!r}"
            )
        valid = ranges.get(key)
        problem = valid.problem(key, value) if valid is not None else None
        if problem:  # the range declared beside the field (families/ranges.py)
            raise SpecError(f"{where}: {ctx}: {problem}")


def _matches(value: Any, hint: Any) -> bool:
    """Does a TOML value fit a settings field's annotation? (int is accepted for float.)"""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint in (str, bool):
        return isinstance(value, hint)
    if origin in (tuple, list):
        if not isinstance(value, list):
            return False
        item = args[0] if args else Any
        return all(_matches(v, item) for v in value)
    if origin is dict:
        if not isinstance(value, dict):
            return False
        key_t, val_t = args if args else (Any, Any)
        return all(_matches(k, key_t) and _matches(v, val_t) for k, v in value.items())
    if typing.get_origin(hint) is typing.Literal:
        return value in args
    return isinstance(value, hint) if isinstance(hint, type) else True


def _type_name(hint: Any) -> str:
    if isinstance(hint, type):
        return hint.__name__
    return str(hint).replace("typing.", "")


def _groups(raw: Any, experiments: Mapping[str, ExperimentSpec], where: str, ctx: str) -> tuple[str, ...]:
    """An experiment's ``groups``: a list of names, none a family's name."""
    if not (isinstance(raw, list) and all(isinstance(g, str) for g in raw)):
        raise SpecError(f"{where}: {ctx}.groups: expected a list of group names, got {raw!r}")
    for group in raw:
        _safe_name(group, where, f"{ctx}.groups")
        if group in known_families():
            raise SpecError(f"{where}: {ctx}.groups: {group!r} is a family's name; name the group otherwise")
    return tuple(raw)

"""The family contract: every built-in family meets it, bad families are named, and plug-ins
are found through the ``tactile_rl.families`` entry-point group and ``TRL_FAMILY_MODULES``."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.families import FAMILY_NAMES, get_family, known_families
from tactile_rl.families.base import Family, FamilyContract, FamilyError, check_family
from tactile_rl.runner.synthetic import SyntheticSettings
from tactile_rl.runner.synthetic import run as synthetic_run
from tests.cli.test_cli import snapshot


@pytest.mark.parametrize("name", FAMILY_NAMES)
def test_every_built_in_family_meets_the_contract_with_its_real_entry_points(name: str) -> None:
    family = get_family(name)
    assert isinstance(family, FamilyContract)
    assert check_family(family, name, resolve_lazy=True) is family
    assert family.name == name and family.tasks


def test_the_synthetic_family_meets_it_too() -> None:
    from tactile_rl.runner.synthetic import FAMILY

    contract: FamilyContract = FAMILY  # mypy checks Family against the Protocol here
    assert check_family(contract, "synthetic") is FAMILY


@dataclasses.dataclass
class _Mutable:
    steps: int = 1


@dataclasses.dataclass(frozen=True)
class _NoDefault:
    steps: int


def _one_arg(job: object) -> None:
    pass


@pytest.mark.parametrize(("family", "message"), [
    (Family("x", _Mutable, synthetic_run, tasks=("t",)), "settings_type _Mutable is not frozen"),
    (Family("x", _NoDefault, synthetic_run, tasks=("t",)), "settings steps of _NoDefault have no default"),
    (Family("x", SyntheticSettings, synthetic_run, tasks=("../up",)), "tasks ['../up'] are not safe names"),
    (Family("x", SyntheticSettings, synthetic_run, tasks=()), "tasks must be a non-empty tuple"),
    (Family("x", SyntheticSettings, _one_arg, tasks=("t",)), "run(job) cannot be called with 2"),  # type: ignore[arg-type]
    (Family("x", SyntheticSettings, None, tasks=("t",)), "run is None; a family needs run(job, recorder)"),  # type: ignore[arg-type]
    (Family("x", SyntheticSettings, synthetic_run, tasks=("t",), report_keys=["a"]),  # type: ignore[arg-type]
     "report_keys must be None or a tuple"),
    (Family("y", SyntheticSettings, synthetic_run, tasks=("t",)), "registered as 'x' but its name is 'y'"),
    (object(), "object lacks name, settings_type"),
])
def test_check_family_names_what_is_wrong(family: object, message: str) -> None:
    with pytest.raises(FamilyError, match="family 'x'") as info:
        check_family(family, "x")
    assert message in str(info.value)


PLUGIN = """
from tactile_rl.families.base import Family
from tactile_rl.runner.synthetic import SyntheticSettings, run

FAMILY = Family(name="{name}", settings_type=SyntheticSettings, run=run, tasks={tasks!r})
"""

REGISTRY = """
schema = 1
[families.{family}]
title = "a plug-in"
[families.{family}.budgets.tiny]
steps = 4
[families.{family}.budgets.small]
steps = 8
[families.{family}.budgets.paper]
steps = 16

[[experiments]]
id = "P1"
family = "{family}"
tasks = ["work"]
"""


def _install_plugin(root: Path, entries: dict[str, str], modules: dict[str, str]) -> None:
    """A distribution as pip leaves it: a package and a dist-info with entry_points.txt."""
    for module, source in modules.items():
        (root / module).mkdir(parents=True)
        (root / module / "__init__.py").write_text(source)
    info = root / "trl_plugin_demo-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: trl-plugin-demo\nVersion: 0.1\n")
    lines = "".join(f"{name} = {value}\n" for name, value in entries.items())
    (info / "entry_points.txt").write_text(f"[tactile_rl.families]\n{lines}")


@pytest.fixture
def plugin_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "site"
    _install_plugin(
        root,
        {"demo": "trl_demo_family", "demo_obj": "trl_demo_obj:FAMILY", "missing": "trl_no_such_module",
         "unsafe": "trl_unsafe_family"},
        {"trl_demo_family": PLUGIN.format(name="demo", tasks=("work",)),
         "trl_demo_obj": PLUGIN.format(name="demo_obj", tasks=("work",)),
         "trl_unsafe_family": PLUGIN.format(name="unsafe", tasks=("work", "../up"))},
    )
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.delenv("TRL_FAMILY_MODULES", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_entry_point_plugins_are_discovered_as_modules_or_objects(plugin_dir: Path) -> None:
    names = known_families()
    assert names[:3] == FAMILY_NAMES
    assert {"demo", "demo_obj", "missing", "unsafe"} <= set(names)
    demo = get_family("demo")
    assert demo.name == "demo" and demo.run is synthetic_run
    assert get_family("demo_obj").name == "demo_obj"
    with pytest.raises(FamilyError, match="entry point missing = 'trl_no_such_module'.*cannot be loaded"):
        get_family("missing")
    with pytest.raises(FamilyError, match=r"tasks \['../up'\] are not safe names"):
        get_family("unsafe")


def test_the_environment_variable_wins_over_an_entry_point_of_the_same_name(
    plugin_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TRL_FAMILY_MODULES", "demo=trl_demo_obj:FAMILY")
    with pytest.raises(FamilyError, match="registered as 'demo' but its name is 'demo_obj'"):
        get_family("demo")


def _trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_an_entry_point_family_runs_through_the_cli(plugin_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (plugin_dir / "experiments.toml").write_text(REGISTRY.format(family="demo"))
    db = plugin_dir / "results.db"
    code, out, err = _trl(capsys, "--db", f"sqlite:///{db}", "run", "P1", "--seeds", "2", "--budget", "tiny")
    assert code == 0, out + err
    con = sqlite3.connect(db)
    try:
        assert con.execute("SELECT family, status FROM runs").fetchall() == [("demo", "done")] * 2
        assert con.execute("SELECT count(*) FROM metrics WHERE key = 'value'").fetchone() == (8,)
    finally:
        con.close()


@pytest.mark.parametrize(("family", "message"), [
    ("missing", "error: entry point missing = 'trl_no_such_module' (group tactile_rl.families) cannot be "
                "loaded: ModuleNotFoundError"),
    ("unsafe", "error: entry point unsafe = 'trl_unsafe_family' (group tactile_rl.families): family 'unsafe': "
               "tasks ['../up'] are not safe names"),
])
def test_a_broken_plugin_is_one_line_exit_2_and_the_store_unchanged(
    plugin_dir: Path, capsys: pytest.CaptureFixture[str], family: str, message: str
) -> None:
    (plugin_dir / "experiments.toml").write_text(REGISTRY.replace("{family}", "demo"))
    db = plugin_dir / "results.db"
    assert _trl(capsys, "--db", f"sqlite:///{db}", "run", "P1", "--budget", "tiny")[0] == 0
    before = snapshot(db)
    (plugin_dir / "experiments.toml").write_text(REGISTRY.format(family=family))
    code, out, err = _trl(capsys, "--db", f"sqlite:///{db}", "run", "P1", "--budget", "tiny")
    assert code == 2
    assert err.startswith(message) and err.count("\n") == 1, err
    assert snapshot(db) == before


def test_report_keys_declared_lazily_are_read_and_checked_when_resolved() -> None:
    from tactile_rl.families.base import lazy, report_keys_of

    declared = Family("x", SyntheticSettings, synthetic_run, tasks=("t",),
                      report_keys=lazy("tactile_rl.families.tactile.report:REPORT_KEYS"))
    assert report_keys_of(declared) == ("test/success_rate", "test/mean_q", "e11/*")
    wrong = Family("x", SyntheticSettings, synthetic_run, tasks=("t",), report_keys=lazy("os:sep"))
    assert check_family(wrong, "x") is wrong  # not imported unless asked
    with pytest.raises(FamilyError, match="report_keys must be None or a tuple of str, got '/'"):
        check_family(wrong, "x", resolve_lazy=True)
    with pytest.raises(FamilyError, match="report_keys must be None or a tuple of str"):
        report_keys_of(wrong)


@pytest.mark.parametrize("name", FAMILY_NAMES)
def test_every_family_checks_its_settings_the_same_way(name: str) -> None:
    """Choices (``Literal`` fields) are the registry's check at load; rules across fields and
    ranges are the settings dataclass's own ``__post_init__``, a ``ValueError`` naming them."""
    settings_type = get_family(name).settings_type
    assert "__post_init__" in vars(settings_type), f"{name}: {settings_type.__name__} has no __post_init__"
    assert not hasattr(__import__(settings_type.__module__, fromlist=["_"]), "validate")
    field, value = {"contour": ("epsilon_decay", -1.0), "tactile": ("gamma", 1.5), "curricula": ("batch_size", 1)}[name]
    with pytest.raises(ValueError, match=field):
        settings_type(**{field: value})

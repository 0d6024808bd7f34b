"""``trl run/queue/plan … --set KEY=VALUE``: a setting overridden for one command, checked as
the registry's settings are, layered last, part of the run's settings and key, and marked by
``trl show``; with the synthetic family and the real curricula and tactile families at tiny."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.specs import load_registry, settings_to_json
from tactile_rl.store import RunInfo, Store


def _runs(tmp_path: Path) -> list[RunInfo]:
    db = tmp_path / "results.db"
    if not db.exists():
        return []
    store = Store.open(f"sqlite:///{db}")
    try:
        return store.list_runs()
    finally:
        store.close()


def test_an_override_changes_the_stored_settings_and_the_key_and_show_marks_it(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S1", "--budget", "tiny", "--set", "steps=4", "--set", "increment=uniform"]) == 0
    (run,) = _runs(tmp_path)
    assert (run.settings["steps"], run.settings["increment"], run.status) == (4, "uniform", "done")
    assert run.overrides == ["increment", "steps"]
    capsys.readouterr()
    # the same override again (a TOML string this time) is the same run: done, skipped
    assert main(["run", "S1", "--budget", "tiny", "--set", 'increment="uniform"', "--set", "steps=4"]) == 0
    assert "1 run(s) already done, skipped" in capsys.readouterr().out
    assert len(_runs(tmp_path)) == 1
    # without it: another run, the registry's settings, another hash, nothing marked
    assert main(["queue", "S1", "--budget", "tiny"]) == 0
    first, plain = _runs(tmp_path)
    assert (plain.settings["steps"], plain.settings["increment"], plain.overrides) == (10, "normal", None)
    assert first.settings_hash != plain.settings_hash
    assert {k: v for k, v in first.settings.items() if k not in ("steps", "increment")} == \
        {k: v for k, v in plain.settings.items() if k not in ("steps", "increment")}
    # an override that gives the registry's own value changes nothing: the same run, unmarked
    capsys.readouterr()
    assert main(["queue", "S1", "--budget", "tiny", "--set", "steps=10"]) == 0
    assert "queued 0 run(s); 0 already done; 1 already queued or running" in capsys.readouterr().out
    assert len(_runs(tmp_path)) == 2
    assert main(["show", str(first.id)]) == 0
    out = capsys.readouterr().out
    assert '"steps": 4' in out and '"increment": "uniform"' in out  # the settings, printed
    assert 'from --set: increment = "uniform", steps = 4' in out.splitlines()
    assert main(["show", str(plain.id)]) == 0
    assert "from --set" not in capsys.readouterr().out


@pytest.mark.parametrize(("given", "error"), [
    (["stepz=7"], "error: --set stepz=7: no setting 'stepz'; the family's settings: checkpoint_every, cpus, "
                  "crash_at_step, fail_at_step, increment, step_s, steps, wait_at_step, wait_for, work "
                  "(experiment S1, family synthetic)"),
    (["steps=abc"], "error: --set steps=abc: steps takes int (a TOML value), not 'abc' (experiment S1, family synthetic)"),
    (["steps=2.5"], "error: --set steps=2.5: steps takes int (a TOML value), not 2.5 (experiment S1, family synthetic)"),
    (["steps=0"], "error: --set steps=0: steps = 0: must be at least 1 (experiment S1, family synthetic)"),
    (["cpus=0"], "error: --set cpus=0: cpus = 0: must be > 0 (experiment S1, family synthetic)"),
    (["increment=gauss"], "error: --set increment=gauss: increment takes one of 'normal', 'uniform', not 'gauss' "
                          "(experiment S1, family synthetic)"),
    (["steps.x=1"], "error: --set steps.x=1: steps is not a table; set it whole: --set steps=VALUE "
                    "(experiment S1, family synthetic)"),
    (["steps"], "error: --set steps: expected KEY=VALUE, a setting's name and its value "
                "(e.g. --set lr_actor=0.0005, --set timesteps.reach=1000)"),
    (["steps=3", "steps=4"], "error: --set steps=3 and --set steps=4 both set steps; give each setting once"),
    # the settings' own rules across fields, as at load
    (["wait_at_step=2"], "error: --set wait_at_step=2: experiment 'S1', budget tiny, task work: "
                         "wait_at_step = 2: needs wait_for, the file to wait for"),
])
@pytest.mark.parametrize("command", ["run", "queue", "plan"])
def test_a_bad_override_is_refused_in_one_line_and_nothing_is_stored(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        command: str, given: list[str], error: str) -> None:
    args = [command, "S1", "--budget", "tiny"] + [a for g in given for a in ("--set", g)]
    assert main(args) == 2
    assert capsys.readouterr().err == error + "\n"
    assert _runs(tmp_path) == []


def test_plan_prices_the_overridden_settings(synthetic: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "S1", "--budget", "tiny", "--json", "--set", "steps=7"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["units_per_run"] == 7.0  # the override's steps, not the registry's 10
    assert main(["plan", "S1", "--budget", "tiny", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["units_per_run"] == 10.0


def test_overrides_on_real_families_at_tiny(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TRL_EXPERIMENTS", raising=False)
    monkeypatch.setenv("TRL_DB", f"sqlite:///{tmp_path / 'results.db'}")
    registry = load_registry(Path(__file__).parents[2] / "tactile_rl" / "experiments.toml")
    (plain,) = registry.expand(["phase1-all"], [0], "tiny")
    # one entry of curricula's per-phase table; the other entries keep the registry's values
    assert main(["queue", "phase1-all", "--budget", "tiny", "--set", "timesteps.reach=1000"]) == 0
    (run,) = _runs(tmp_path)
    assert run.settings["timesteps"] == {**plain.settings["timesteps"], "reach": 1000}
    assert plain.settings["timesteps"]["reach"] != 1000 and run.settings_hash != plain.settings_hash
    assert run.overrides == ["timesteps.reach"]
    # a run it needs keeps the registry's settings unless the command names its experiment too
    assert main(["queue", "phase23-all", "--budget", "tiny", "--set", "timesteps.grasp=64"]) == 0
    later = [r for r in _runs(tmp_path) if r.experiment == "phase23-all"]
    needed = [r for r in _runs(tmp_path) if r.experiment == "phase1-all" and r.overrides is None]
    assert len(later) == 1 and later[0].settings["timesteps"]["grasp"] == 64 and len(needed) == 1
    assert needed[0].settings_hash == plain.settings_hash
    # a Literal choice, as a bare word or a TOML string: the same run
    assert main(["queue", "E4", "--task", "Egg", "--budget", "tiny", "--set", "replay=pooled"]) == 0
    assert main(["queue", "E4", "--task", "Egg", "--budget", "tiny", "--set", 'replay="pooled"']) == 0
    assert "queued 0 run(s); 0 already done; 1 already queued or running" in capsys.readouterr().out
    (e4,) = [r for r in _runs(tmp_path) if r.experiment == "E4"]
    (registry_e4,) = registry.expand(["E4"], [0], "tiny", ["Egg"])
    assert e4.settings == {**registry_e4.settings, "replay": "pooled"} and e4.overrides == ["replay"]
    assert settings_to_json(registry.resolve_settings(registry.experiments["E4"], "Egg", "tiny"))["replay"] != "pooled"
    assert main(["show", str(e4.id)]) == 0
    shown = capsys.readouterr().out.splitlines()
    assert 'from --set: replay = "pooled"' in shown and any('"replay": "pooled"' in line for line in shown)
    stored = len(_runs(tmp_path))
    refused = {
        ("phase1-all", "timesteps.reach=-1"): "timesteps.reach = -1: must be ≥ 0 (experiment phase1-all, family curricula)",
        ("phase1-all", "timesteps.lift=3"): "timesteps has no entry 'lift'; its entries: reach, reach_hold, grasp, "
                                            "pick_place (experiment phase1-all, family curricula)",
        ("phase1-all", "normalize.reach=old"): "normalize.reach takes one of 'none', 'new', 'seed_obs', not 'old' "
                                               "(experiment phase1-all, family curricula)",
        ("E4", "lr_actor=-0.1"): "lr_actor = -0.1: must be > 0 (experiment E4, family tactile)",
        ("E4", "hidden=wide"): "hidden takes int (a TOML value), not 'wide' (experiment E4, family tactile)",
        ("E4", "replay=shared"): "replay takes one of 'per_worker', 'pooled', not 'shared' (experiment E4, family tactile)",
    }
    for (exp, given), error in refused.items():
        assert main(["queue", exp, "--budget", "tiny", "--set", given]) == 2
        assert capsys.readouterr().err == f"error: --set {given}: {error}\n"
    # every experiment named must have the setting: the one whose family lacks it is named
    assert main(["queue", "phase1-all", "E4", "--budget", "tiny", "--set", "n_envs=3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --set n_envs=3: no setting 'n_envs'; the family's settings: action_l2, ")
    assert err.endswith("(experiment E4, family tactile)\n") and len(err.splitlines()) == 1
    assert len(_runs(tmp_path)) == stored  # nothing more queued

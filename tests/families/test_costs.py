"""The families' cost classes (``Family.costs``): which runs share a measurement, and how many
items a run counts. Nothing here is timed; one test plans contour at ``tiny`` for real."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.families import get_family
from tactile_rl.families.costs import CostPart
from tactile_rl.families.curricula import costs as curricula_costs
from tactile_rl.families.curricula.settings import PHASES, CurriculaSettings
from tactile_rl.families.tactile.costs import observation_size
from tactile_rl.families.tactile.settings import TactileSettings
from tactile_rl.specs import default_registry_path, load_registry, settings_from_json


def costs(family: str, task: str, settings: object) -> list[CostPart]:
    declared = getattr(get_family(family), "costs", None)
    assert declared is not None
    return list(declared(task, settings))


def parts(family: str, task: str, settings: object) -> dict[str, CostPart]:
    return {p.name: p for p in costs(family, task, settings)}


def test_tactile_conditions_share_classes_by_hand_and_observation_size_not_by_name() -> None:
    def of(condition: str, task: str = "Egg") -> dict[str, CostPart]:
        return parts("tactile", task, TactileSettings(condition=condition))  # type: ignore[arg-type]

    e2 = of("E2")
    for same in ("E3", "E4", "E8", "E9", "E10"):  # 153 values on the 92-sensor hand
        assert {n: p.class_json for n, p in of(same).items()} == {n: p.class_json for n, p in e2.items()}
    e1, e6 = of("E1"), of("E6")
    assert e1["env step"].class_json == e2["env step"].class_json  # same hand, same task
    assert e1["learner cycle"].class_json != e2["learner cycle"].class_json  # 61 values, not 153
    assert json.loads(e6["env step"].class_json)["hand"] == "dense"
    assert json.loads(e6["learner cycle"].class_json)["observation"] == 983
    block = of("E2", "Block")
    assert block["env step"].class_json != e2["env step"].class_json  # another task steps differently
    assert block["learner cycle"].class_json == e2["learner cycle"].class_json  # the learner does not care
    # A paper epoch: 50 cycles × 38 episodes and 10 test rounds × 38 episodes, of 100 steps.
    s = TactileSettings(condition="E2")
    assert e2["env step"].items == s.epochs * (50 + 10) * 38 * 100
    assert e2["learner cycle"].items == s.epochs * 50
    assert not e2["learner cycle"].parallel and not e2["env step"].parallel  # vec_env "dummy": one process
    assert parts("tactile", "Egg", dataclasses.replace(s, vec_env="subproc"))["env step"].parallel


def test_e11_counts_its_probe_episodes_on_the_probed_hand() -> None:
    (only,) = costs("tactile", "Egg", TactileSettings(condition="E11", probe_episodes=20))
    assert only.name == "env step" and only.items == 20 * 100
    assert only.class_json == parts("tactile", "Egg", TactileSettings(condition="E4"))["env step"].class_json


def test_observation_sizes_are_the_papers_less_the_goal() -> None:
    # Paper dims (observation + 7 goal values): E1 68, E2-E4/E8-E10 160, E5 84, E7 112; ours E6 990.
    expected = {"E1": 61, "E2": 153, "E3": 153, "E4": 153, "E5": 77, "E6": 983, "E7": 105, "E8": 153, "E9": 153,
                "E10": 153}
    assert {c: observation_size(c) for c in expected} == expected


def test_observation_size_matches_the_built_env() -> None:
    from tactile_rl.families.tactile.envs import make_env

    for condition in ("E1", "E5", "E7"):
        env = make_env("Egg", condition)
        try:
            assert env.observation_space["observation"].shape == (observation_size(condition),)  # type: ignore[index]
        finally:
            env.close()


def test_curricula_classes_follow_the_image_branch_and_count_whole_rollouts() -> None:
    from tactile_rl.families.curricula import ppo

    for curriculum in ("all", "random", "developed"):
        s = CurriculaSettings(curriculum=curriculum, timesteps={"reach": 1000, "reach_hold": 50_000,
                                                                "grasp": 49_152, "pick_place": 49_153})
        for phase in PHASES:
            assert curricula_costs.phase_timesteps(s, phase) == ppo.phase_timesteps(s, phase)
            assert curricula_costs.evaluations(s, phase) == len(ppo.chunk_rollouts(s, phase))
            off = curricula_costs.image_mode(s, phase) == "off"
            assert off == ppo.camera_always_off(curriculum, phase)
            assert (curricula_costs.image_mode(s, phase) == "trained") == ppo._cnn_trains(s, phase)
    paper = CurriculaSettings()
    # four parts per phase; Reach and Reach-Hold (camera on, CNN frozen) share their PPO classes
    chain = costs("curricula", "chain", paper)
    assert len(chain) == 4 * len(PHASES)
    by_phase = [chain[i:i + 4] for i in range(0, len(chain), 4)]
    assert by_phase[0][2].class_json == by_phase[1][2].class_json
    assert by_phase[0][2].class_json != by_phase[2][2].class_json  # Grasp trains the CNN
    assert by_phase[0][0].class_json != by_phase[1][0].class_json  # but steps other envs
    assert by_phase[3][2].items == ppo.phase_timesteps(paper, "pick_place") * paper.n_epochs["pick_place"]
    assert by_phase[0][0].parallel and not by_phase[0][1].parallel  # 96 subprocess envs; evaluation in-process
    developed = costs("curricula", "chain", CurriculaSettings(curriculum="developed"))
    assert json.loads(developed[2].class_json)["image"] == "off"


def test_contour_runs_of_a_seed_share_one_classifier(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    registry = load_registry(default_registry_path(None))
    keys = registry.expand(["contour"], [0], "tiny", None)
    classes = {k.experiment: parts("contour", k.task, settings_from_json("contour", k.settings)) for k in keys}
    # the classifier is its own run (the learners need it): one part each
    assert {e: sorted(p) for e, p in classes.items()} == {
        "classifier": ["classifier"], "Q": ["learning and trials"], "CLUP": ["learning and trials"],
        "Q-decay": ["learning and trials"]}
    assert classes["Q"]["learning and trials"].class_json == classes["Q-decay"]["learning and trials"].class_json
    assert classes["Q"]["learning and trials"].class_json != classes["CLUP"]["learning and trials"].class_json

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TRL_DB", f"sqlite:///{tmp_path / 'results.db'}")
    assert main(["plan", "contour", "--seeds", "2", "--budget", "tiny", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    by_part = {(c["part"], c["cost_class"].get("learner")): c for c in plan["measurements"]}
    assert by_part[("classifier", None)]["items"] == 2  # once per seed: the seed's classifier run
    assert by_part[("learning and trials", "q")]["items"] == 4 and by_part[("learning and trials", "clup")]["items"] == 2
    rows = {r["experiment"]: r for r in plan["rows"]}
    classifier = by_part[("classifier", None)]["index"]
    assert rows["classifier"]["runs"] == 2 and rows["classifier"]["measurements"] == [classifier]
    assert classifier not in rows["Q"]["measurements"] and classifier not in rows["CLUP"]["measurements"]

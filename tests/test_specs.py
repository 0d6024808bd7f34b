"""Registry loading, validation errors (file, key, expectation) and expansion into run keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from tactile_rl.families.base import DEFAULT_BUDGETS
from tactile_rl.specs import PACKAGED_REGISTRY, SpecError, load_registry


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(text)
    return path


def test_packaged_registry_holds_every_experiment_of_the_three_studies() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    groups = registry.groups()
    assert groups["contour"] == ["classifier", "Q", "CLUP", "Q-decay"]
    assert {registry.experiments[e].needs for e in ("Q", "CLUP", "Q-decay")} == {("classifier",)}
    assert groups["tactile"] == [f"E{i}" for i in range(1, 12)]  # the -curve runs: by id only
    assert groups["curricula"] == ["all", "random", "developed", "scratch"]
    for exp in registry.experiments.values():
        if exp.family == "tactile":
            curve = exp.id.endswith("-curve")  # the learning-curve evidence: one task
            if exp.id in ("fetchpush", "fetchreach"):  # the agent checks on the peer tasks (test_fetch*.py)
                assert exp.tasks == ({"fetchpush": "FetchPush", "fetchreach": "FetchReach"}[exp.id],)
                continue
            assert exp.tasks == (("BlockRotateXYZ",) if curve else ("Egg", "BlockRotateXYZ", "PenRotate", "Block"))
    assert registry.experiments["E11"].needs == ("E4",)
    assert [e.id for e in registry.resolve_ids(["tactile", "E1-curve"])][-2:] == ["E11", "E1-curve"]


def test_in_group_false_leaves_an_experiment_out_of_its_family_group(synthetic: Path, tmp_path: Path) -> None:
    path = write(tmp_path, BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n'
                 '[[experiments]]\nid = "B"\nfamily = "synthetic"\ntasks = ["work"]\nin_group = false\n')
    registry = load_registry(path)
    assert registry.groups()["synthetic"] == ["A"]
    assert [k.experiment for k in registry.expand(["synthetic"], [0], "tiny")] == ["A"]
    assert [k.experiment for k in registry.expand(["B"], [0], "tiny")] == ["B"]


def test_named_groups_gather_experiments_left_out_of_their_family(synthetic: Path, tmp_path: Path) -> None:
    path = write(tmp_path, BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n'
                 '[[experiments]]\nid = "B"\nfamily = "synthetic"\ntasks = ["work"]\nin_group = false\n'
                 'groups = ["study"]\n'
                 '[[experiments]]\nid = "C"\nfamily = "synthetic"\ntasks = ["work"]\ngroups = ["study"]\n')
    registry = load_registry(path)
    assert registry.groups()["synthetic"] == ["A", "C"]
    assert registry.groups()["study"] == ["B", "C"]
    assert [k.experiment for k in registry.expand(["study"], [0, 1], "tiny")] == ["B", "B", "C", "C"]
    packaged = load_registry(PACKAGED_REGISTRY)
    assert packaged.groups()["phase1"] == ["phase1-all", "phase1-random", "phase1-developed"]
    assert "phase1-all" not in packaged.groups()["curricula"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('groups = "study"\n', r"groups: expected a list of group names, got 'study'"),
        ('groups = ["synthetic"]\n', r"groups: 'synthetic' is a family's name"),
        ('groups = ["A"]\n', r"group 'A' is also an experiment id"),
    ],
)
def test_bad_groups_are_named(synthetic: Path, tmp_path: Path, extra: str, message: str) -> None:
    path = write(tmp_path, BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n' + extra)
    with pytest.raises(SpecError, match=message):
        load_registry(path)


def test_tactile_paper_budget_has_the_papers_epochs_per_task() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    keys = registry.expand(["E2"], [0], "paper")
    epochs = {k.task: k.settings["epochs"] for k in keys}
    assert epochs == {"Egg": 1000, "BlockRotateXYZ": 300, "PenRotate": 1000, "Block": 2000}
    assert all(k.settings["workers"] == 19 and k.settings["cycles"] == 50 for k in keys)
    assert all(k.settings["batches_per_cycle"] == 40 for k in keys)


def test_curricula_random_keeps_its_own_entropy_and_kl_and_table_settings_merge() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    random_paper = registry.expand(["random"], [0], "paper")[0].settings
    assert random_paper["ent_coef"]["grasp"] == 0.015
    assert random_paper["target_kl"]["pick_place"] == 0.05
    developed = registry.expand(["developed"], [0], "paper")[0].settings
    assert developed["learning_rate"] == {"reach": 3e-4, "reach_hold": 1e-4, "grasp": 5e-5, "pick_place": 1e-4}
    assert developed["timesteps"]["pick_place"] == 10_000_000


def test_expand_groups_seeds_and_tasks(synthetic: Path) -> None:
    registry = load_registry(synthetic)
    keys = registry.expand(["synthetic"], [0, 1, 2], "tiny")
    assert [(k.experiment, k.seed) for k in keys][:3] == [("S1", 0), ("S1", 1), ("S1", 2)]
    assert len(keys) == 9
    assert keys[0].settings["steps"] == 10
    assert keys[0].settings_hash == keys[1].settings_hash
    assert keys[0].settings_hash != registry.expand(["S1"], [0], "small")[0].settings_hash


@pytest.mark.parametrize(
    ("ids", "seeds", "budget", "tasks", "message"),
    [
        (["nope"], [0], "tiny", None, "unknown experiment or group 'nope'"),
        (["S1"], [0], "huge", None, "unknown budget 'huge'"),
        (["S1"], [], "tiny", None, "no seeds requested"),
        (["S1"], [-1], "tiny", None, "non-negative"),
        (["S1"], [0], "tiny", ["Egg"], "unknown task 'Egg'"),
    ],
)
def test_bad_requests(
    synthetic: Path, ids: list[str], seeds: list[int], budget: str, tasks: list[str] | None, message: str
) -> None:
    registry = load_registry(synthetic)
    with pytest.raises(SpecError, match=message):
        registry.expand(ids, seeds, budget, tasks)


BASE = """
[families.synthetic]
[families.synthetic.budgets.tiny]
[families.synthetic.budgets.small]
[families.synthetic.budgets.paper]
"""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("schema = 1\nbogus = 3\n" + BASE, "top level: unknown key 'bogus'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nsettings = { stepz = 3 }\n',
         r"experiments\[0\] \(id 'A'\).settings: unknown setting 'stepz' for family synthetic; expected one of"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nsettings = { steps = "ten" }\n',
         r"settings.steps: expected int, got str 'ten'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n'
         '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n', "duplicate experiment id 'A'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "chess"\ntasks = ["work"]\n', "unknown family 'chess'"),
        ('[families.synthetic]\n[families.synthetic.budgets.tiny]\n'
         '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\n', "no settings for budget 'small'"),
        (BASE + '[families.synthetic.budgets.large]\n', "unknown budget 'large'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = "work"\n', "expected a non-empty list of strings"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["chess"]\n', "unknown task 'chess'"),
        ("this is = = not toml", "not valid TOML"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "Z"\n',
         "experiment 'A': needs unknown experiment 'Z'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "B"\n'
         '[[experiments]]\nid = "B"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = ["C"]\n'
         '[[experiments]]\nid = "C"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "A"\n',
         "dependency cycle A → B → C → A"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "A"\n',
         "dependency cycle A → A"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work", "rest"]\nneeds = "B"\n'
         '[[experiments]]\nid = "B"\nfamily = "synthetic"\ntasks = ["work"]\n',
         "needs 'B', which has no task 'rest'"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = 3\n',
         "needs: expected an experiment id or a list of them"),
        (BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work"]\nin_group = "no"\n',
         r"in_group: expected bool, got str 'no'"),
    ],
)
def test_invalid_registries_name_the_file_key_and_expectation(
    synthetic: Path, tmp_path: Path, text: str, message: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(SpecError, match=message) as info:
        load_registry(path)
    assert str(path) in str(info.value)


def test_missing_registry_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="registry file not found"):
        load_registry(tmp_path / "missing.toml")


def test_needs_expand_into_the_dependency_keys_of_the_same_task_seed_and_budget(
        synthetic: Path, tmp_path: Path) -> None:
    path = write(tmp_path, BASE + '[[experiments]]\nid = "A"\nfamily = "synthetic"\ntasks = ["work", "rest"]\n'
                 'settings = { steps = 4 }\n'
                 '[[experiments]]\nid = "B"\nfamily = "synthetic"\ntasks = ["rest"]\nneeds = "A"\n')
    registry = load_registry(path)
    [key] = registry.expand(["B"], [3], "tiny")
    [needed] = key.needs
    assert (needed.experiment, needed.task, needed.seed, needed.budget) == ("A", "rest", 3, "tiny")
    assert needed.settings["steps"] == 4 and needed.needs == ()


# ----------------------------------------------------------------- budgets as data
MEDIUM = """
schema = 1
budgets = ["tiny", "small", "medium", "paper"]
[families.synthetic.budgets.tiny]
steps = 10
[families.synthetic.budgets.small]
steps = 30
[families.synthetic.budgets.medium]
steps = 45
[families.synthetic.budgets.paper]
steps = 60

[[experiments]]
id = "S1"
family = "synthetic"
tasks = ["work"]
"""


def test_a_registry_declares_its_budgets_in_order_and_a_fourth_one_runs(synthetic: Path, tmp_path: Path) -> None:
    registry = load_registry(write(tmp_path, MEDIUM))
    assert registry.budgets == ("tiny", "small", "medium", "paper")
    [key] = registry.expand(["S1"], [0], "medium")
    assert (key.budget, key.settings["steps"]) == ("medium", 45)
    with pytest.raises(SpecError, match=r"unknown budget 'large'; choose from: tiny, small, medium, paper"):
        registry.expand(["S1"], [0], "large")


def test_a_registry_without_budgets_has_tiny_small_paper(synthetic: Path) -> None:
    assert load_registry(synthetic).budgets == DEFAULT_BUDGETS == ("tiny", "small", "paper")
    assert load_registry(PACKAGED_REGISTRY).budgets == DEFAULT_BUDGETS  # declared there, the same three


@pytest.mark.parametrize(
    ("budgets", "message"),
    [
        ('"tiny"', r"budgets: expected a non-empty list of budget names in order"),
        ("[]", r"budgets: expected a non-empty list"),
        ('["tiny", "small", "tiny"]', r"budgets: 'tiny' is listed twice"),
        ('["tiny", "../up"]', r"budgets: '../up' is not a valid name"),
        # a budget table the declaration lacks, and a declared budget that no level sets
        ('["tiny", "small", "paper"]', r"families.synthetic.budgets.medium: unknown budget 'medium'; "
                                       r"expected one of tiny, small, paper \(the registry's top-level budgets\)"),
        ('["tiny", "small", "medium", "paper", "huge"]', r"no settings for budget 'huge'"),
    ],
)
def test_bad_budget_declarations_are_named(synthetic: Path, tmp_path: Path, budgets: str, message: str) -> None:
    path = write(tmp_path, MEDIUM.replace('budgets = ["tiny", "small", "medium", "paper"]', f"budgets = {budgets}"))
    with pytest.raises(SpecError, match=message) as info:
        load_registry(path)
    assert str(path) in str(info.value)


def test_a_curricula_task_that_its_phases_do_not_train_fails_at_load(tmp_path: Path) -> None:
    """scratch trains pick_place alone: a task that names a phase must list only that phase."""
    text = PACKAGED_REGISTRY.read_text().replace(
        'settings = { curriculum = "all", phases = ["pick_place"]',
        'settings = { curriculum = "all", phases = ["reach", "pick_place"]', 1)
    assert text != PACKAGED_REGISTRY.read_text()
    path = write(tmp_path, text)
    with pytest.raises(SpecError) as info:
        load_registry(path)
    assert str(info.value) == (
        f"{path}: experiment 'scratch', budget tiny, task pick_place: task 'pick_place' trains that phase "
        "alone, but phases = ['reach', 'pick_place']; set phases = ['pick_place'] or use task 'chain' "
        "(phases: reach, reach_hold, grasp, pick_place)")

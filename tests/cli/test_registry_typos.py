"""The registry catches every typo at load: choices, per-phase table keys, the settings'
own checks, unsafe ids and tasks. Each case runs the CLI: exit 2, one line, store unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.specs import PACKAGED_REGISTRY
from tests.cli.test_cli import snapshot
from tests.conftest import SYNTHETIC_REGISTRY

BAD_ENTRIES = {
    "contour learner": ('family = "contour"\ntasks = ["bag"]\nsettings = { learner = "sarsa" }',
                        "settings.learner: expected Literal['q', 'clup'], got str 'sarsa'"),
    "contour contour name": ('family = "contour"\ntasks = ["bag"]\nsettings = { learning_contour = "ziplock" }',
                             "settings.learning_contour: expected Literal['industrial_bag'"),
    "contour range": ('family = "contour"\ntasks = ["bag"]\nsettings = { actions = 0 }',
                      ".settings: actions = 0: must be at least 1"),
    "contour __post_init__": ('family = "contour"\ntasks = ["bag"]\nsettings = { epsilon = 0.1, epsilon_min = 0.2 }',
                              "budget tiny, task bag: need epsilon_min ≤ epsilon"),
    "tactile condition": ('family = "tactile"\ntasks = ["Egg"]\nsettings = { condition = "E12" }',
                          "settings.condition: expected Literal['E1', 'E2'"),
    "tactile vec_env": ('family = "tactile"\ntasks = ["Egg"]\nsettings = { vec_env = "mpi" }',
                        "settings.vec_env: expected Literal['dummy', 'subproc'], got str 'mpi'"),
    "curricula curriculum": ('family = "curricula"\ntasks = ["chain"]\nsettings = { curriculum = "bogus" }',
                             "settings.curriculum: expected Literal['all', 'random', 'developed']"),
    "curricula phases": ('family = "curricula"\ntasks = ["chain"]\nsettings = { phases = ["fly"] }',
                         "settings.phases: expected tuple[Literal['reach', 'reach_hold', 'grasp', 'pick_place']"),
    "curricula per-phase key": ('family = "curricula"\ntasks = ["chain"]\nsettings = { timesteps = { rech_hold = 5 } }',
                                "settings.timesteps: unknown entry 'rech_hold'; expected one of reach, reach_hold, grasp, "
                                "pick_place"),
    "curricula per-phase key in a budget": (
        'family = "curricula"\ntasks = ["chain"]\nbudgets.tiny = { learning_rate = { graps = 1e-4 } }',
        "budgets.tiny.learning_rate: unknown entry 'graps'"),
    "tactile task": ('family = "tactile"\ntasks = ["../Egg"]',
                     "tasks: '../Egg' is not a valid name; use letters, digits, '_', '-' and '.', not starting with '.'"),
}
BAD_IDS = {
    "id climbing out": ("../../escape", "id: '../../escape' is not a valid name"),
    "id with a slash": ("a/b", "id: 'a/b' is not a valid name"),
    "hidden id": (".hidden", "id: '.hidden' is not a valid name"),
    "reserved id": ("_cache", "id: '_cache' is not a valid name; use letters, digits, '_', '-' and '.', not "
                              "starting with '.' (_cache is reserved)"),
}


def _registry(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(PACKAGED_REGISTRY.read_text() + SYNTHETIC_REGISTRY.replace("schema = 1\n", "") + extra)
    return path


def _run(capsys: pytest.CaptureFixture[str], tmp_path: Path, registry: Path, *args: str) -> tuple[int, str]:
    code = main(["--experiments", str(registry), "--db", f"sqlite:///{tmp_path / 'results.db'}", *args])
    out, err = capsys.readouterr()
    return code, err if code else out


@pytest.fixture
def stored(synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> list[tuple]:
    """A store holding a done synthetic run, made from the full registry; its snapshot."""
    code, out = _run(capsys, tmp_path, _registry(tmp_path), "run", "S1", "--budget", "tiny")
    assert code == 0, out
    return snapshot(tmp_path / "results.db")


def _assert_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path, registry: Path, message: str,
                    before: list[tuple]) -> None:
    for args in (["run", "S1", "--budget", "tiny"], ["list"]):
        code, err = _run(capsys, tmp_path, registry, *args)
        assert code == 2, err
        assert err.startswith("error: ") and err.count("\n") == 1, err
        assert message in err, err
        assert str(registry) in err
    assert snapshot(tmp_path / "results.db") == before


@pytest.mark.parametrize("case", BAD_ENTRIES, ids=str)
def test_a_bad_setting_fails_the_registry_at_load(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, stored: list[tuple], case: str
) -> None:
    body, message = BAD_ENTRIES[case]
    registry = _registry(tmp_path, f'\n[[experiments]]\nid = "TYPO"\n{body}\n')
    _assert_refused(capsys, tmp_path, registry, message, stored)


@pytest.mark.parametrize("case", BAD_IDS, ids=str)
def test_an_unsafe_experiment_id_fails_the_registry_at_load(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, stored: list[tuple], case: str
) -> None:
    exp_id, message = BAD_IDS[case]
    registry = _registry(tmp_path, f'\n[[experiments]]\nid = "{exp_id}"\nfamily = "synthetic"\ntasks = ["work"]\n')
    _assert_refused(capsys, tmp_path, registry, message, stored)
    assert not (tmp_path.parent / "escape").exists()


def test_a_valid_table_entry_and_dotted_id_still_load(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, stored: list[tuple]
) -> None:
    registry = _registry(tmp_path, '\n[[experiments]]\nid = "v1.2-b_c"\nfamily = "curricula"\ntasks = ["chain"]\n'
                                   'settings = { timesteps = { reach_hold = 5 } }\n')
    code, out = _run(capsys, tmp_path, registry, "list")
    assert code == 0 and "v1.2-b_c" in out

"""Choice settings are ``Literal`` types. Where the implementing module reads its choices from
the ``Literal`` (``get_args``), there is one list and nothing to compare; these tests guard the
choices that name rows of a data table (contours, conditions, reward phases, Gym ids), which
must stay equal to the table, so the registry rejects a typo at load."""

from __future__ import annotations

import dataclasses
import typing

import pytest

from tactile_rl.families import FAMILY_NAMES, get_family


def test_contour_choices_match_the_learners_and_contours() -> None:
    from tactile_rl.families.contour import settings
    from tactile_rl.families.contour.contours import CONTOURS

    assert set(typing.get_args(settings.ContourName)) == set(CONTOURS)
    assert settings.LEARNERS == ("q", "clup")
    assert settings.REWARD_SOURCES == ("truth", "classifier")


def test_tactile_choices_match_the_conditions_and_env_versions() -> None:
    from tactile_rl.families.tactile import settings
    from tactile_rl.families.tactile.conditions import CONDITIONS
    from tactile_rl.families.tactile.envs import ENV_VERSIONS
    from tactile_rl.families.tactile.experiment import PROBE

    assert typing.get_args(settings.ConditionId) == (*CONDITIONS, PROBE)
    assert ENV_VERSIONS == ("v1",)  # read from settings.EnvVersion, the one list


def test_curricula_choices_match_the_sensor_curricula_and_phases() -> None:
    from tactile_rl.families.curricula import settings
    from tactile_rl.families.curricula.registration import GYM_IDS
    from tactile_rl.families.curricula.rewards import PHASE_TABLE
    from tactile_rl.families.curricula.sensors import DEVELOPED_MASKS

    assert settings.PHASES == tuple(PHASE_TABLE) == tuple(GYM_IDS) == tuple(DEVELOPED_MASKS)


@pytest.mark.parametrize("name", FAMILY_NAMES)
def test_every_string_setting_is_a_choice_or_documented_free_text(name: str) -> None:
    settings_type = get_family(name).settings_type
    hints = typing.get_type_hints(settings_type)
    free = [f.name for f in dataclasses.fields(settings_type) if hints[f.name] is str]
    assert free == [], f"{name}: plain str settings {free}; make them Literal[...]"

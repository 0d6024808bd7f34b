"""Every built-in family's cost parts measure at their own settings: what ``trl plan`` times
when the store holds no finished run and no cached cost measurement. Each probe builds its settings
from the run's (a learner cycle without gradient steps, one env, a short phase), so a probe
whose settings the family's own checks refuse would stop every plan of that family."""

from __future__ import annotations

import pytest

from tactile_rl.families import get_family
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry

REGISTRY = load_registry(PACKAGED_REGISTRY)
ONE_PER_FAMILY = (("CLUP", "bag"), ("E2", "BlockRotateXYZ"), ("developed", "chain"))


@pytest.mark.parametrize(("experiment", "task"), ONE_PER_FAMILY)
def test_each_cost_part_measures_a_positive_cost_per_item(experiment: str, task: str) -> None:
    exp = REGISTRY.experiments[experiment]
    settings = REGISTRY.resolve_settings(exp, task, "tiny")
    costs = getattr(get_family(exp.family), "costs", None)
    assert costs is not None, f"{exp.family} declares no cost parts"
    parts = costs(task, settings)
    assert parts
    for part in parts:
        measured = part.measure()
        assert measured.cpu_s_per_item > 0, (part.name, measured)
        assert part.items > 0

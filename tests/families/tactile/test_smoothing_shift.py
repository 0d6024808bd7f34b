"""``studies/tactile_smoothing_shift.py``, the command behind the smoothing table of
docs/tactile.md: on its synthetic curves a trailing window dates every convergence epoch
exactly two epochs after the centred one."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from tactile_rl.families.tactile import paper
from tests.scripts import load_study


def _script() -> ModuleType:
    return load_study("tactile_smoothing_shift")


def test_the_synthetic_curves_rise_to_the_papers_levels_at_the_papers_epochs() -> None:
    script = _script()
    p = script.logistic(300, 0.92, 0.98 * 0.92, 129)
    assert p.size == 300 and p[128] == pytest.approx(0.98 * 0.92)  # epoch 129
    assert np.all(np.diff(p) > 0) and p[0] < 0.01 and p[-1] == pytest.approx(0.92, abs=1e-4)


def test_trailing_dates_every_synthetic_curve_two_epochs_later() -> None:
    rows = _script().summary(["BlockRotateXYZ", "PenRotate"], draws=8, seed=0)
    assert [(r["task"], r["curve"]) for r in rows] == [
        ("BlockRotateXYZ", "E1"), ("BlockRotateXYZ", "E2"), ("PenRotate", "E1"), ("PenRotate", "E2")]
    for r in rows:
        assert r["exact_trailing"] == r["exact_centred"] + 2
        assert r["shift_min"] == r["shift_max"] == 2.0
        assert r["dated"] + r["neither"] + r["one_only"] == r["draws"] == 8
        assert r["trailing"] == r["centred"] + 2
    e2 = rows[3]
    assert e2["ratio_trailing"] < e2["ratio_centred"]  # both epochs + 2: the ratio shrinks


def test_the_papers_ratios_with_every_epoch_two_later() -> None:
    rows = {r["experiment"]: r for r in _script().paper_ratios()}
    assert "E7" not in rows  # its epochs are nan in Table 5
    e2 = rows["E2"]
    assert e2["task"] == "PenRotate"
    assert e2["ratio"] == pytest.approx(125 / 41) and e2["shifted"] == pytest.approx(127 / 43)
    assert all(abs(r["change"]) < 0.1 for r in rows.values())
    assert math.isclose(rows["E10"]["shifted"], (129 + 2) / (paper.CONVERGENCE_EPOCHS["BlockRotateXYZ"]["E10"] + 2))

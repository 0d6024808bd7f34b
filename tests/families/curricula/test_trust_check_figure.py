"""``scripts/curricula_trust_check.py --plot``: the trust-check figure says what it shows."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pandas as pd

from tests.families.curricula.test_report import svg_text
from tests.scripts import load_script


def script() -> ModuleType:
    return load_script("curricula_trust_check")


def rows(n_envs: int, seed: int, success: list[float], cpu: bool) -> pd.DataFrame:
    steps = [49_152.0 * (i + 1) for i in range(len(success))]
    frame = pd.DataFrame({"curriculum": "developed", "n_envs": n_envs, "seed": seed, "timesteps": steps,
                          "success_rate": success, "mean_reward": 0.0,
                          "train_s": [s / 300 * (1 + seed) for s in steps], "fps": 300.0})
    if cpu:
        frame["train_cpu_s"] = [s / 700 for s in steps]
    return frame


def test_old_rows_without_cpu_time_get_no_seconds_panel(tmp_path: Path) -> None:
    frames = pd.concat([rows(8, 0, [0.0, 0.5, 0.9], cpu=False), rows(96, 1, [0.0, 0.1, 0.35], cpu=False)])
    path = script().plot(frames, tmp_path / "trust.svg", ["curricula-trust.csv"])
    text = svg_text(path)
    assert ("Phase 1A (Reach): PPO success rate against timesteps, developed sensors; one line per "
            "curriculum, env count and seed; dashed: the trust check's bar 0.9") in text
    assert "paper: Table 4 trains Reach for 5·10⁵ timesteps on 96 envs" in text
    assert "wall-clock" not in text.split("paper:")[0] and "training CPU time" not in text
    assert ("no seconds panel: these rows carry wall-clock only, measured under different machine "
            "loads, so their seconds compare nothing.") in text
    assert "never reached the 0.9 bar within the run: developed, 96 envs, seed 1 (best 0.35)." in text
    assert "seed 0 (best" not in text  # seed 0 reached 0.9
    assert text.endswith("scripts/curricula_trust_check.py · developed · seeds 0, 1 · 8, 96 envs, "
                         "500,000 timesteps budget · from curricula-trust.csv")
    assert " 200k " in text and "200000" not in text


def test_rows_with_cpu_time_are_drawn_against_it_and_wall_clock_only_when_asked(tmp_path: Path) -> None:
    frames = rows(8, 0, [0.0, 0.5, 0.95], cpu=True)
    text = svg_text(script().plot(frames, tmp_path / "a.svg"))
    assert "training CPU time (s)" in text and "no seconds panel" not in text
    assert "against timesteps and training CPU time, developed sensors" in text
    assert "training wall-clock" not in text and "never reached" not in text
    both = svg_text(script().plot(frames, tmp_path / "b.svg", wall_clock=True))
    assert "training CPU time (s)" in both and "training wall-clock (s), one machine load (as run)" in both

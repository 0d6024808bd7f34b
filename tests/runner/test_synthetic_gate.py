"""The synthetic family's gate (``wait_at_step`` / ``wait_for``): a run that waits, at a step the
test names, for a file the test creates, so that tests act on a run while it certainly runs,
however fast or loaded the machine; and settings without it keep their stored runs' keys."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import pytest

from tactile_rl.families.base import Job, MemoryRecorder
from tactile_rl.runner.synthetic import FAMILY, SyntheticSettings
from tactile_rl.specs import settings_hash


class GateRecorder(MemoryRecorder):
    """Sets ``reached`` when the checkpoint at ``step`` is recorded: the run is then at the gate."""

    def __init__(self, step: int) -> None:
        super().__init__()
        self.reached = threading.Event()
        self._name = f"checkpoint-{step}.json"

    def artifact(self, kind: str, path: Path) -> None:
        super().artifact(kind, path)
        if Path(path).name == self._name:
            self.reached.set()


def test_a_run_waits_at_its_gate_until_the_file_exists(tmp_path: Path) -> None:
    gate = tmp_path / "gate"
    settings = SyntheticSettings(steps=20, checkpoint_every=5, wait_at_step=10, wait_for=str(gate))
    recorder = GateRecorder(10)
    job = Job("G", "synthetic", "work", 0, "tiny", settings, tmp_path, tmp_path)
    thread = threading.Thread(target=FAMILY.run, args=(job, recorder), daemon=True)
    thread.start()
    assert recorder.reached.wait(timeout=120)  # a bound on a broken run, not a wait relied on
    assert thread.is_alive()  # it cannot pass the gate: the file is not there
    assert max(step for step, *_ in recorder.rows) == 9
    gate.touch()
    thread.join(timeout=120)
    assert not thread.is_alive()
    assert sorted({step for step, *_ in recorder.rows}) == list(range(20))

    # Resumed past the gate, or with the file there: nothing waits (the file is gone again).
    gate.unlink()
    resumed = dataclasses.replace(job, resume_from=tmp_path / "checkpoint-15.json")
    FAMILY.run(resumed, MemoryRecorder())
    with_file = dataclasses.replace(job, run_dir=tmp_path / "again")
    with_file.run_dir.mkdir()
    gate.touch()
    FAMILY.run(with_file, MemoryRecorder())


def test_a_gate_needs_its_file_and_settings_without_one_keep_their_hash() -> None:
    with pytest.raises(ValueError, match="wait_at_step = 3: needs wait_for"):
        SyntheticSettings(wait_at_step=3)
    fields = dataclasses.asdict(SyntheticSettings(steps=7))
    before = {k: v for k, v in fields.items() if k not in ("wait_at_step", "wait_for")}
    assert settings_hash(fields, SyntheticSettings.HASH_NEUTRAL) == settings_hash(before)
    gated = {**fields, "wait_at_step": 3, "wait_for": "/tmp/gate"}
    assert settings_hash(gated, SyntheticSettings.HASH_NEUTRAL) != settings_hash(before)

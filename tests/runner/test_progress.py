"""The live display's time left, per run and for the whole command: rendered into a string
console that rich takes for a terminal, from the events workers send, on a clock the test
advances (so no number depends on how fast this machine is), and from a real run."""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rich.console import Console

from tactile_rl.runner.events import EmitFn, Event, RunEnded, RunProgress, RunStarted
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.orchestrate import ExitCode, execute_runs
from tactile_rl.runner.progress import ProgressDisplay
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import RunStatus, Store

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\r")
TIME = r"\d+:\d\d:\d\d"


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Screen:
    """A terminal of ``width`` columns writing into a string; ``frame()`` is the last drawing."""

    def __init__(self, width: int = 120) -> None:
        self.file = io.StringIO()
        self.console = Console(file=self.file, force_terminal=True, width=width, color_system=None)

    def frame(self, display: ProgressDisplay) -> dict[str, str]:
        """Draw the display now; its rows by their first word (``all`` for the command's)."""
        self.file.seek(0)
        self.file.truncate()
        display.refresh()
        rows = [" ".join(line.split()) for line in ANSI.sub("\n", self.file.getvalue()).splitlines() if line.strip()]
        return {row.split()[0]: row for row in rows}


def test_time_left_per_run_and_for_the_whole_command() -> None:
    clock, screen = Clock(), Screen()
    display = ProgressDisplay(screen.console, total_runs=2, live=True, clock=clock)
    a, b = "S1/work/seed0/paper", "S1/work/seed1/paper"
    with display:
        display(RunStarted(1, a, 100))
        rows = screen.frame(display)
        assert rows[a].endswith("0/100 0:00:00 -:--:-- left")  # nothing to measure a speed on yet
        assert "0/2" in rows["all"] and rows["all"].endswith("-:--:-- left")

        # Set-up took 30 s, then one step a second from step 10 (a resumed run's first event).
        clock.now += 30
        display(RunProgress(1, 10, 100, "cycle", {}))
        for step in (20, 30, 40, 50):
            clock.now += 10
            display(RunProgress(1, step, 100, "cycle", {}))
        rows = screen.frame(display)
        # 50 steps left at 1 step/s: 50 s; elapsed counts from the run's start.
        assert re.search(r"50/100 cycle 0:01:10 0:00:50 left$", rows[a]), rows[a]
        # The command: 0.9 of run 1's work takes 90 s, so run 1's last 5/9 and run 2 take 140 s.
        assert re.search(r"0/2 0:01:10 0:02:20 left$", rows["all"]), rows["all"]
        assert display.time_left == 140

        clock.now += 50
        display(RunProgress(1, 100, 100, "cycle", {}))
        display(RunEnded(1, RunStatus.DONE, 80.0, {"value": 3.0}))
        display(RunStarted(2, b, 200))
        rows = screen.frame(display)
        assert a not in rows and "1/2" in rows["all"]
        assert rows[b].endswith("0/200 0:00:00 -:--:-- left")
        # Run 2 not yet moving: run 1's own pace (1/90 of a run a second) says 90 s for it.
        left = display.time_left
        assert left is not None and 85 <= left <= 95, left

        for step in (1, 41, 81):
            clock.now += 20
            display(RunProgress(2, step, 200, "cycle", {}))
        rows = screen.frame(display)
        assert re.search(r"81/200 cycle 0:01:00 0:01:00 left$", rows[b]), rows[b]  # 2 steps/s, 119 left
        assert re.search(rf"1/2 {TIME} {TIME} left$", rows["all"]), rows["all"]

        clock.now += 60
        display(RunProgress(2, 200, 200, "cycle", {}))
        display(RunEnded(2, RunStatus.DONE, 120.0, {"value": 5.0}))
        rows = screen.frame(display)
        assert set(rows) == {"all"} and re.search(r"2/2 0:04:00 0:00:00 left$", rows["all"]), rows["all"]


def test_a_run_of_unknown_length_shows_no_time_left_and_the_command_counts_it_at_its_end() -> None:
    clock, screen = Clock(), Screen()
    display = ProgressDisplay(screen.console, total_runs=2, live=True, clock=clock)
    with display:
        display(RunStarted(1, "X/t/seed0/tiny", None))
        for step in (1, 2, 3):
            clock.now += 10
            display(RunProgress(1, step, None, "steps", {}))
        rows = screen.frame(display)
        assert "left" not in rows["X/t/seed0/tiny"] and rows["all"].endswith("-:--:-- left")
        display(RunEnded(1, RunStatus.DONE, 30.0, {}))
        display(RunStarted(2, "X/t/seed1/tiny", None))
        clock.now += 30
        display(RunEnded(2, RunStatus.FAILED, 30.0, {}))
        assert screen.frame(display)["all"].endswith("2/2 0:01:00 0:00:00 left")


def test_without_a_terminal_each_ended_run_line_says_what_the_command_has_left() -> None:
    clock, out = Clock(), io.StringIO()
    display = ProgressDisplay(Console(file=out, width=160), total_runs=3, live=False, clock=clock)
    events: list[Event] = [RunStarted(1, "S1/work/seed0/tiny", 10)]
    for step in range(1, 11):
        events.append(RunProgress(1, step, 10, "synthetic", {}))
    with display:
        for event in events:
            clock.now += 2
            display(event)
        display(RunEnded(1, RunStatus.DONE, 20.0, {"value": 1.5}))
        display(RunStarted(2, "S1/work/seed1/tiny", 10))
        display(RunEnded(2, RunStatus.FAILED, 0.0, {}))
        display(RunStarted(3, "S1/work/seed2/tiny", 10))
        display(RunEnded(3, RunStatus.DONE, 0.0, {}))
    first, second, third = out.getvalue().splitlines()
    # From its second event on, run 1 did 8/9 of its work (the part left at its first event)
    # in 16 s: 18 s a run, so 36 s for the two left.
    assert first == "S1/work/seed0/tiny: done in 20.0 s value 1.5 · 1/3 runs ended, 0:00:36 left"
    assert second.startswith("S1/work/seed1/tiny: failed in 0.0 s · 2/3 runs ended, ")
    assert third == "S1/work/seed2/tiny: done in 0.0 s"


QUICK = """
[[experiments]]
id = "QUICK"
family = "synthetic"
tasks = ["work"]
settings = { steps = 150, step_s = 0.01, checkpoint_every = 0 }
"""


def test_a_real_run_shows_a_time_left_on_each_frame_it_can(synthetic: Path, tmp_path: Path) -> None:
    """The events of real synthetic runs through the inline executor, a frame drawn after each:
    once a run has moved, its row and the command's show a time left in H:MM:SS."""
    synthetic.write_text(synthetic.read_text() + QUICK)
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    ids = store.enqueue(load_registry(synthetic).expand(["QUICK"], [0], "tiny")).queued
    config = WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "runs"), flush_s=0.0)
    screen = Screen()
    frames: list[dict[str, str]] = []

    @contextmanager
    def shown(total: int) -> Iterator[EmitFn]:
        with ProgressDisplay(screen.console, total_runs=total, live=True) as display:
            def emit(event: Event) -> None:
                display(event)
                frames.append(screen.frame(display))
            yield emit

    with InlineExecutor() as executor:
        assert execute_runs(store, ids, executor, shown, config).code == ExitCode.OK
    label = "QUICK/work/seed0/tiny"
    steps = [int(found[1]) for f in frames if label in f and (found := re.search(r" (\d+)/150 ", f[label]))]
    midway = [f[label] for f in frames if label in f and re.search(r" ([1-9]\d?|1[0-4]\d)/150 ", f[label])]
    assert len(set(steps)) >= 3, steps  # its first step, at least one after half a second, its last
    timed = [row for row in midway if re.search(rf" {TIME} left$", row)]
    assert timed, midway  # once the bar has two samples, mid-run
    for row in timed:  # under a minute of 150 steps of 10 ms each is left at any point
        h, m, s = map(int, re.search(rf"({TIME}) left$", row).group(1).split(":"))
        assert h == 0 and m == 0 and (m, s) != (0, 0), row
    assert re.search(r"1/1 .* 0:00:00 left$", frames[-1]["all"]), frames[-1]["all"]
    store.close()

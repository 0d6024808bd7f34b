"""--workers against this machine's CPUs (issue 30 part 5): more than the CPUs is said in one
line on stderr, more than 4 × refused without --yes, nothing stored; with --ray-address the
workers are a cluster's and not counted here. The machine's CPU count is set by the test."""

from __future__ import annotations

from pathlib import Path

import pytest

import tactile_rl.cli as cli
from tactile_rl.cli import main


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def one_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli, "machine_cpus", lambda: 1)


def test_the_cpus_are_this_process_s_share() -> None:
    import os

    assert cli.machine_cpus() == len(os.sched_getaffinity(0)) >= 1


def test_more_workers_than_cpus_warn_in_one_line_and_run(synthetic: Path, one_cpu: None,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny", "--workers", "2")
    assert code == 0, out + err
    assert err == ("warning: --workers 2 is more than this machine's 1 CPU(s): the runs share them, each slower, "
                   "and finish no sooner\n")


@pytest.mark.parametrize("command", [["run", "S1", "--budget", "tiny"], ["worker"]])
def test_more_than_four_times_the_cpus_is_refused_without_yes(synthetic: Path, tmp_path: Path, one_cpu: None,
                                                              capsys: pytest.CaptureFixture[str],
                                                              command: list[str]) -> None:
    code, out, err = trl(capsys, *command, "--workers", "5")
    assert code == 2 and out == ""
    assert err == ("error: --workers 5 is more than 4 × this machine's 1 CPU(s); give --yes to start that many "
                   "anyway, or fewer: 1 use this machine whole\n")
    assert not (tmp_path / "results.db").exists()  # refused before anything is stored
    code, out, err = trl(capsys, "worker", "--workers", "5", "--yes")  # nothing queued: nothing starts
    assert code == 0 and err.startswith("warning: --workers 5 is more than this machine's 1 CPU(s)")
    assert "nothing to run" in out


def test_a_ray_cluster_s_workers_are_not_this_machine_s(synthetic: Path, one_cpu: None,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    cli._check_workers(64, yes=False, ray_address="ray://head:10001")  # not refused
    assert capsys.readouterr().err == ""  # nor warned

"""``trl plan``: one measurement per cost class, kept in the store and reused; finished runs of
the same settings; runs larger than a node; packing onto nodes; the JSON output."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.runner.plan import pack
from tactile_rl.store import Store
from tactile_rl.store.cost_measurements import find_measurements, measurement_count, this_machine


def plan_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[dict, str]:
    assert main(["plan", *args, "--json"]) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


def test_packing_fills_every_node_longest_runs_first() -> None:
    assert pack([(1.0, 1)] * 4, nodes=2, cpus_per_node=1) == 2.0
    assert pack([(1.0, 1)] * 4, nodes=1, cpus_per_node=4) == 1.0
    assert pack([(3.0, 2), (1.0, 1), (1.0, 1), (1.0, 1)], nodes=1, cpus_per_node=3) == 3.0
    assert pack([], nodes=3, cpus_per_node=8) == 0.0


def test_one_measurement_per_cost_class_kept_in_the_store_and_reused(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # S1, S2 and CRASH differ in settings that do not change what a step costs: one class.
    plan, err = plan_json(capsys, "S1", "S2", "CRASH", "--seeds", "3", "--budget", "paper")
    assert err.count("measuring synthetic step") == 1
    (cal,) = plan["measurements"]
    assert (cal["family"], cal["part"], cal["cost_class"], cal["source"]) == (
        "synthetic", "step", {"work": 0, "step_s": 0.0}, "measured now")
    assert cal["items"] == 3 * 3 * 60 and cal["machine"] == this_machine().describe()
    assert [(r["experiment"], r["runs"], r["basis"], r["measurements"]) for r in plan["rows"]] == [
        (e, 3, "priced: #1", [1]) for e in ("S1", "S2", "CRASH")]
    assert plan["cpu_hours"] == pytest.approx(cal["cpu_hours"])
    assert plan["rows"][0]["cpu_hours_per_run"] == pytest.approx(60 * cal["cpu_s_per_item"] / 3600)

    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    assert measurement_count(store) == 1 and store.list_runs() == []  # a measurement kept, nothing queued
    (stored,) = find_measurements(store, this_machine(), cal["package_version"]).values()

    # The second plan measures nothing: same row, same numbers, said to be cached.
    again, err = plan_json(capsys, "S1", "S2", "CRASH", "--seeds", "3", "--budget", "paper")
    assert "measuring" not in err
    assert measurement_count(store) == 1
    (cached,) = again["measurements"]
    assert cached["source"] == "cached" and cached["cpu_s_per_item"] == stored.cpu_s_per_item
    assert cached["measured_at"] == stored.measured_at.isoformat() + "Z"
    assert again["cpu_hours"] == plan["cpu_hours"]

    # Another cost class (small: work = 5) is measured once more; --remeasure measures again.
    small, err = plan_json(capsys, "S1", "--budget", "small")
    assert small["measurements"][0]["cost_class"] == {"work": 5, "step_s": 0.0}
    assert err.count("measuring") == 1 and measurement_count(store) == 2
    _, err = plan_json(capsys, "S1", "S2", "--budget", "paper", "--remeasure")
    assert err.count("measuring") == 1 and measurement_count(store) == 3

    # The text output names the measurement and where it came from.
    assert main(["plan", "S1", "--budget", "paper"]) == 0
    out = capsys.readouterr().out
    assert "Measurements: CPU-seconds per item on" in out and "cached: measured" in out
    store.close()


def test_finished_runs_of_the_same_settings_are_used_as_measured(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S1", "--seeds", "2", "--budget", "tiny"]) == 0
    capsys.readouterr()
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    runs = store.list_runs()
    seconds = sorted((r.finished_at - r.started_at).total_seconds()
                     for r in runs if r.finished_at is not None and r.started_at is not None)
    assert len(seconds) == 2
    before = store.metric_count()

    plan, err = plan_json(capsys, "S1", "--seeds", "5", "--budget", "tiny")
    (row,) = plan["rows"]
    assert (row["experiment"], row["task"], row["runs"]) == ("S1", "work", 5)
    assert row["basis"] == "measured: 2 finished run(s) of these settings (wall-clock × CPUs)"
    assert row["cpu_hours_per_run"] == pytest.approx(sum(seconds) / 2 / 3600)  # the median of two
    assert plan["measurements"] == [] and "measuring" not in err
    # Another budget has other settings: those runs say nothing about it, so it is measured.
    plan, err = plan_json(capsys, "S1", "--budget", "paper")
    assert plan["rows"][0]["basis"] == "priced: #1" and "measuring" in err
    assert store.metric_count() == before and len(store.list_runs()) == 2  # nothing queued
    store.close()


def _with_cpus(registry: Path, experiment: str, cpus: int) -> None:
    head = f'id = "{experiment}"\nfamily = "synthetic"\ntasks = ["work"]\n'
    text = registry.read_text()
    assert head in text
    registry.write_text(text.replace(head, head + f"budgets.paper = {{ cpus = {cpus} }}\n"))


def test_runs_larger_than_a_node_get_cpu_hours_and_a_note_instead_of_a_wall_clock(
        synthetic: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _with_cpus(synthetic, "S1", 19)
    plan, _ = plan_json(capsys, "S1", "--seeds", "2", "--budget", "paper", "--cpus-per-node", "16")
    (row,) = plan["rows"]
    assert row["cpus_per_run"] == 19 and row["fits_on_a_node"] is False and row["cpu_hours"] > 0
    assert plan["wall_hours"] is None and plan["runs_too_large"] == 2 and plan["cpus_per_node_needed"] == 19
    assert plan["cpu_hours"] == pytest.approx(row["cpu_hours"])

    assert main(["plan", "S1", "--seeds", "2", "--budget", "paper", "--cpus-per-node", "16"]) == 0
    out = capsys.readouterr().out
    assert "needs 19 CPUs, a node has 16" in out
    assert ("2 run(s) need up to 19 CPUs, more than a node's 16: no wall-clock for them "
            "(give --cpus-per-node ≥ 19)") in " ".join(out.split())
    assert "CPU-hours" in out

    # With runs that fit beside it, those get their wall-clock and the large ones are named.
    plan, _ = plan_json(capsys, "S1", "S2", "--seeds", "2", "--budget", "paper", "--cpus-per-node", "16")
    fits = {r["experiment"]: r["fits_on_a_node"] for r in plan["rows"]}
    assert fits == {"S1": False, "S2": True}
    assert plan["wall_hours"] is not None and plan["wall_hours"] > 0 and plan["runs_too_large"] == 2


def test_bad_cluster_sizes_are_a_one_line_error_and_create_no_store(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "S1", "--nodes", "0", "--cpus-per-node", "4"]) == 2
    assert capsys.readouterr().err == "error: --nodes and --cpus-per-node must be at least 1, got 0 and 4\n"
    assert not (tmp_path / "results.db").exists()


def test_the_json_output_holds_totals_rows_and_measurements(
        synthetic: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan, _ = plan_json(capsys, "S1", "--seeds", "4", "--budget", "paper", "--nodes", "2", "--cpus-per-node", "1")
    assert set(plan) == {"cpu_hours", "cpu_days", "nodes", "cpus_per_node", "wall_hours", "runs_too_large",
                         "cpus_per_node_needed", "machine", "rows", "measurements"}
    assert (plan["nodes"], plan["cpus_per_node"], plan["runs_too_large"]) == (2, 1, 0)
    (row,) = plan["rows"]
    assert set(row) == {"experiment", "task", "budget", "runs", "cpus_per_run", "units_per_run", "cpu_hours_per_run",
                        "cpu_hours", "wall_hours_per_run", "fits_on_a_node", "basis", "measurements"}
    assert row["units_per_run"] == 60 and row["wall_hours_per_run"] == pytest.approx(row["cpu_hours_per_run"])
    # 4 equal runs on 2 one-CPU nodes: two after one another on each.
    assert plan["wall_hours"] == pytest.approx(2 * row["wall_hours_per_run"])
    assert plan["cpu_days"] == pytest.approx(plan["cpu_hours"] / 24)
    (cal,) = plan["measurements"]
    assert set(cal) == {"index", "family", "part", "cost_class", "cpu_s_per_item", "items", "cpu_hours", "source",
                        "measured_at", "machine", "package_version", "git_revision", "load_average", "detail"}


def test_a_family_without_costs_is_timed_by_short_runs_per_experiment_and_task(
        synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "costless_synthetic.py").write_text(
        "import dataclasses\nfrom tactile_rl.runner.synthetic import FAMILY as _FAMILY\n"
        "FAMILY = dataclasses.replace(_FAMILY, costs=None)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("TRL_FAMILY_MODULES", "synthetic=costless_synthetic")
    plan, err = plan_json(capsys, "S1", "S2", "--seeds", "2", "--budget", "paper")
    # one class per experiment and task, announced in one line
    assert err.count("measuring synthetic run unit") == 1 and "run unit on this machine: 2 cost classes …" in err
    assert [c["cost_class"]["experiment"] for c in plan["measurements"]] == ["S1", "S2"]
    assert all(c["detail"].startswith(("short runs of 5 and 10 run unit(s)", "a short run of 10 run unit(s)"))
               for c in plan["measurements"])
    assert [r["measurements"] for r in plan["rows"]] == [[1], [2]]
    assert plan["rows"][0]["cpu_hours_per_run"] == pytest.approx(60 * plan["measurements"][0]["cpu_s_per_item"] / 3600)
    again, err = plan_json(capsys, "S1", "S2", "--seeds", "2", "--budget", "paper")
    assert "measuring" not in err and {c["source"] for c in again["measurements"]} == {"cached"}


def test_numbers_print_without_exponents_and_class_names_without_unset_settings() -> None:
    from tactile_rl.runner.plan import compact, number_text

    assert [number_text(x) for x in (1750.0, 123456.7, 12.345, 0.000118, 0.0)] == [
        "1,750", "123,457", "12.3", "0.000118", "0"]
    assert compact('{"batch_size": null, "hidden": 512, "task": "Egg"}') == "hidden=512, task=Egg"

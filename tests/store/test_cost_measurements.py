"""Cost measurements (``store/cost_measurements.py``; the ``calibrations`` table) on both backends."""

from __future__ import annotations

from tactile_rl.store import Store
from tactile_rl.store.cost_measurements import (
    Machine,
    add_measurement,
    find_measurements,
    measurement_count,
)
from tactile_rl.store.models import CostMeasurement


def test_the_newest_measurement_of_each_class_on_this_machine_and_version(db_url: str) -> None:
    store = Store.open(db_url)
    here, there = Machine("node-a", "CPU X × 2", "Linux x86_64"), Machine("node-b", "CPU X × 2", "Linux x86_64")
    assert find_measurements(store, here, "1.0") == {}
    add_measurement(store, "tactile", "env step", '{"task":"Egg"}', 1e-3, "old", here, "1.0", "abc", 2.5)
    newer = add_measurement(store, "tactile", "env step", '{"task":"Egg"}', 2e-3, "new", here, "1.0", "def", None)
    add_measurement(store, "tactile", "env step", '{"task":"Block"}', 3e-3, "block", here, "1.0", None)
    add_measurement(store, "tactile", "env step", '{"task":"Egg"}', 9.0, "elsewhere", there, "1.0", None)
    add_measurement(store, "tactile", "env step", '{"task":"Egg"}', 8.0, "other code", here, "2.0", None)
    found = find_measurements(store, here, "1.0")
    assert set(found) == {("tactile", "env step", '{"task":"Egg"}'), ("tactile", "env step", '{"task":"Block"}')}
    egg = found[("tactile", "env step", '{"task":"Egg"}')]
    assert egg == newer and (egg.cpu_s_per_item, egg.detail, egg.git_revision) == (2e-3, "new", "def")
    assert egg.machine == here and egg.load_average is None
    assert find_measurements(store, there, "1.0")[("tactile", "env step", '{"task":"Egg"}')].cpu_s_per_item == 9.0
    assert measurement_count(store) == 5
    store.close()


def test_a_store_without_the_table_gets_it_with_its_first_measurement(db_url: str) -> None:
    store = Store.open(db_url)
    CostMeasurement.__table__.drop(store.engine)  # type: ignore[attr-defined]  # as a store from before it
    here = Machine("h", "c", "p")
    assert measurement_count(store) == 0 and find_measurements(store, here, "1.0") == {}
    add_measurement(store, "contour", "classifier", "{}", 26.0, "d", here, "1.0", None)
    assert measurement_count(store) == 1 and len(find_measurements(store, here, "1.0")) == 1
    store.close()

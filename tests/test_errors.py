"""One error type (issue 32 part 5): every error a user can fix derives from ``TrlError``, which
``cli.main`` alone catches (one line, exit 2); adding an error never touches the CLI."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import tactile_rl
from tactile_rl.cli import UsageError, main
from tactile_rl.errors import SpecError, TrlError

USER_ERRORS = {
    "tactile_rl.cli": ["UsageError"],
    "tactile_rl.errors": ["SpecError"],
    "tactile_rl.families.base": ["FamilyError"],
    "tactile_rl.runner.executor": ["ExecutorError"],
    "tactile_rl.runner.legacy": ["ConversionRefused"],
    "tactile_rl.runner.pidfile": ["PidfileError"],
    "tactile_rl.runner.plan": ["PlanError"],
    "tactile_rl.runner.ray_cluster": ["RayUnavailable"],
    "tactile_rl.runner.storage": ["StorageError", "ArtifactMismatch"],
    "tactile_rl.runner.worker": ["StoreUnwritable"],
    "tactile_rl.store.records": ["StoreError", "RunLost"],
}
"""The errors ``trl`` reports as one line; each keeps the built-in error it also is."""
NOT_THE_USERS = {"StopPointReached", "Terminated", "_Refused", "ExportError", "SchemaError", "CheckpointError",
                 "NamespacesUnavailable"}
"""Control flow (a stop point, a SIGTERM), errors converted where they arise into a line with more
context (an export's --out, a store's schema, a checkpoint's run), and the test fixture's."""


def _exception_classes() -> dict[str, type[BaseException]]:
    found: dict[str, type[BaseException]] = {}
    for info in pkgutil.walk_packages(tactile_rl.__path__, "tactile_rl."):
        if info.name.startswith("tactile_rl.families._template") or ".templates" in info.name:
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == info.name:
                found[f"{info.name}.{name}"] = obj
    return found


def test_every_error_a_user_can_fix_is_a_trl_error_and_nothing_else_is_unaccounted_for() -> None:
    classes = _exception_classes()
    users = {f"{module}.{name}" for module, names in USER_ERRORS.items() for name in names}
    assert users <= set(classes), users - set(classes)
    for qualified in users:
        assert issubclass(classes[qualified], TrlError), qualified
    others = {q for q, cls in classes.items() if not issubclass(cls, TrlError)}
    assert {q.rsplit(".", 1)[1] for q in others} <= NOT_THE_USERS, others
    assert issubclass(SpecError, ValueError) and issubclass(UsageError, ValueError)  # as before


def test_the_cli_catches_only_trl_error_by_name() -> None:
    source = inspect.getsource(main)
    caught = [line.strip() for line in source.splitlines() if line.strip().startswith("except ")]
    domain = [c for c in caught if "Error" in c and "TrlError" not in c]
    assert "except TrlError as exc:" in caught and domain == [], caught

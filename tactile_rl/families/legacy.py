"""One-off conversion of checkpoints written by trl before checkpoint files (0.1, schema 2):
folders holding ``state.pt`` (and, for tactile, ``replay_buffer.pkl``), which can only be
read by unpickling them.

Unpickling runs whatever the file says, so trl never does it on its own; ``trl checkpoint
convert`` does it once, for checkpoints the user trusts (their own runs), and writes the
same state as a checkpoint file (``families/checkpoint.py``) that later loads run no code.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from tactile_rl.families.checkpoint import SUFFIX, CheckpointError, RngParts, rng_parts


def _load_state(folder: Path) -> dict[str, Any]:
    import torch as th

    state_file = folder / "state.pt"
    if not state_file.is_file():
        old = folder.with_name(folder.name + ".old") / "state.pt"  # a crash between its renames
        state_file = old if old.is_file() else state_file
    if not state_file.is_file():
        raise CheckpointError(f"{folder} is not an old trl checkpoint folder (no state.pt)")
    state = th.load(state_file, map_location="cpu", weights_only=False)
    if not isinstance(state, dict):
        raise CheckpointError(f"{state_file} holds a {type(state).__name__}, not a trl checkpoint")
    return state


def _rng(rng: dict[str, Any]) -> RngParts:
    return rng_parts(rng["python"], rng["numpy"], rng["torch"])


def _tactile(folder: Path, state: dict[str, Any], out: Path) -> Path:
    from tactile_rl.families.tactile.agent import write_agent_checkpoint

    with open(folder / "replay_buffer.pkl", "rb") as f:
        buffer = pickle.load(f)  # noqa: S301 — the explicit, one-off conversion of a trusted file
    counters = {k: state[k] for k in ("epochs_done", "num_timesteps", "n_updates", "episode_num", "norm_rows")}
    return write_agent_checkpoint(out, counters, state["rng"]["explore"], buffer, state["params"],
                                  state["extra"], _rng(state["rng"]))


def _curricula(state: dict[str, Any], out: Path) -> Path:
    from tactile_rl.families.curricula.ppo import write_chain_checkpoint

    head = {k: state[k] for k in ("settings", "seed", "chain", "phase", "num_timesteps", "n_updates")}
    return write_chain_checkpoint(out, head, state["vecnorm"], state["policy"], state["optimizer"],
                                  _rng(state["rng"]))


def convert(folder: Path) -> Path:
    """Rewrite an old checkpoint folder as ``<folder>.ckpt`` beside it; returns the new file.
    The folder is left in place (remove it once the conversion is recorded)."""
    folder = Path(folder)
    state = _load_state(folder)
    out = folder.with_name(folder.name + SUFFIX)
    if (folder / "replay_buffer.pkl").is_file():
        return _tactile(folder, state, out)
    if "chain" in state and "policy" in state:
        return _curricula(state, out)
    raise CheckpointError(f"{folder}: an old checkpoint of no family trl knows (format {state.get('format')!r})")


__all__ = ["convert"]

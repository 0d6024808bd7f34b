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

import numpy as np

from tactile_rl.families.checkpoint import SUFFIX, CheckpointError, write_checkpoint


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


def _rng_parts(rng: dict[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    version, internal, gauss = rng["python"]
    name, keys, pos, has_gauss, cached = rng["numpy"]
    meta = {"python": [version, list(internal), gauss],
            "numpy": {"name": name, "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)}}
    return {"rng": meta}, {"rng/numpy_keys": np.asarray(keys)}, {"rng/torch": rng["torch"]}


def _tactile(folder: Path, state: dict[str, Any], out: Path) -> Path:
    with open(folder / "replay_buffer.pkl", "rb") as f:
        buffer = pickle.load(f)  # noqa: S301 — the explicit, one-off conversion of a trusted file
    rng_meta, rng_arrays, rng_tensors = _rng_parts(state["rng"])
    replay_meta, replay_arrays = buffer.to_arrays()
    meta = {"family": "tactile", "epochs_done": int(state["epochs_done"]),
            "num_timesteps": int(state["num_timesteps"]), "n_updates": int(state["n_updates"]),
            "episode_num": int(state["episode_num"]), "norm_rows": int(state["norm_rows"]),
            "explore_rng": state["rng"]["explore"], "replay": replay_meta,
            "extra": _jsonable(state["extra"]), **rng_meta}
    arrays = {**{f"replay/{k}": v for k, v in replay_arrays.items()}, **rng_arrays}
    return write_checkpoint(out, meta, arrays, {"params": state["params"], **rng_tensors})


def _curricula(state: dict[str, Any], out: Path) -> Path:
    from tactile_rl.families.curricula.ppo import _jsonish, _vecnorm_to_data

    rng_meta, rng_arrays, rng_tensors = _rng_parts(state["rng"])
    vecnorm_meta, vecnorm_arrays = _vecnorm_to_data(state["vecnorm"])
    meta = {"family": "curricula", "settings": _jsonish(state["settings"]), "seed": int(state["seed"]),
            "chain": state["chain"], "phase": state["phase"], "num_timesteps": int(state["num_timesteps"]),
            "n_updates": int(state["n_updates"]), "vecnorm": vecnorm_meta, **rng_meta}
    tensors = {"policy": state["policy"], "optimizer": state["optimizer"], **rng_tensors}
    return write_checkpoint(out, meta, {**vecnorm_arrays, **rng_arrays}, tensors)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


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

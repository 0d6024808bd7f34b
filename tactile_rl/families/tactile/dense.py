"""E6: the dense-sensor Shadow hand, generated from the upstream 92-sensor asset.

Paper §2.2 and §3 (E6) used a 927-sensor hand whose layout is not published. Our rule:
every one of the 92 sensor sites is cut into a grid of box cells whose edges are as close
as possible to one length, :data:`CELL_EDGE_M`, along each of the site's three axes
(``n = max(1, round(2 · half-size / edge))`` cells per axis, rounding halves up); a box site
is tiled exactly by its cells; a sphere site (the phalanx "tip" sensors) by the cells of
the same grid over its bounding cube that intersect the sphere. Each cell becomes a site
``robot0:T_<parent>__<k>`` with its own MuJoCo touch sensor ``robot0:TS_<parent>__<k>``;
the 92 parent sensors are removed (their sites stay, sensorless), so the upstream touch
environment reads exactly the dense sensors, in parent order. With an edge of 8.75 mm the
rule gives 922 sensors (the paper: 927); the count is stored in ``data/dense_map.json``.

Sites do not collide, so the physics is the 92-sensor hand's (tested step by step). A
MuJoCo touch sensor adds the normal force of every contact of its body whose outward
normal ray meets the site's volume, so a contact can count in several cells (as it can
in several of the 92 sites); the dense readings of a parent sum to at least the parent's
reading, never less, and each cell reads at most its box parent — the measured gap is in
``docs/tactile.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

from tactile_rl.families.tactile import sensors

CELL_EDGE_M = 0.00875
"""Target edge length (m) of a dense-sensor cell; chosen as the edge whose count comes
nearest the paper's 927."""
PAPER_DENSE_COUNT = 927
"""The paper's number of sensors in E6 (§2.2)."""
DENSE_MAP_PATH = sensors.DATA_DIR / "dense_map.json"
_BOX, _SPHERE = 6, 2  # mjtGeom values of the asset's site types


@dataclasses.dataclass(frozen=True)
class Cell:
    """One dense sensor, in its parent site's frame."""

    parent: int
    """Index (0–91) of the 92-sensor site it was cut from."""
    offset: tuple[float, float, float]
    """Centre relative to the parent site's centre, in the parent's axes (m)."""
    half_size: tuple[float, float, float]
    """Half-sizes of the box cell (m)."""


def _cells_per_axis(extent_m: float, edge_m: float) -> int:
    return max(1, int(np.floor(extent_m / edge_m + 0.5)))


def subdivide(site_type: int, size: np.ndarray, edge_m: float = CELL_EDGE_M
              ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Cells ``(offset, half_size)`` of one site (MuJoCo type and ``size``), see the rule
    in the module docstring."""
    if site_type == _BOX:
        half = np.asarray(size, dtype=float)
    elif site_type == _SPHERE:
        half = np.full(3, float(size[0]))
    else:
        raise ValueError(f"site type {site_type}: only boxes and spheres are subdivided")
    counts = [_cells_per_axis(2 * h, edge_m) for h in half]
    cell_half = half / np.asarray(counts)
    cells: list[tuple[np.ndarray, np.ndarray]] = []
    for index in np.ndindex(*counts):
        offset = -half + cell_half * (2 * np.asarray(index) + 1)
        if site_type == _SPHERE:
            nearest = np.clip(0.0, offset - cell_half, offset + cell_half)
            if np.linalg.norm(nearest) > size[0]:
                continue
        cells.append((offset, cell_half.copy()))
    return cells


def dense_layout(model: Any, edge_m: float = CELL_EDGE_M) -> list[Cell]:
    """Every cell of the dense hand, parent by parent in the 92 sensors' order, from a
    compiled 92-sensor model."""
    import mujoco

    layout: list[Cell] = []
    for parent, site_name in enumerate(sensors.sensor_map().sites):
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name)
        for offset, half in subdivide(int(model.site_type[site]), model.site_size[site], edge_m):
            layout.append(Cell(parent, tuple(float(x) for x in offset),  # type: ignore[arg-type]
                               tuple(float(x) for x in half)))  # type: ignore[arg-type]
    return layout


def build_dense_spec(xml_path: str, edge_m: float = CELL_EDGE_M) -> tuple[Any, list[Cell]]:
    """The 92-sensor model at ``xml_path`` as an ``MjSpec`` with every touch sensor replaced
    by its cells' sensors; returns the spec and the layout."""
    import mujoco

    spec = mujoco.MjSpec.from_file(xml_path)
    model = spec.compile()
    layout = dense_layout(model, edge_m)
    smap = sensors.sensor_map()
    for sensor_name in smap.sensors:
        spec.delete(spec.sensor(sensor_name))
    counters = [0] * len(smap.sites)
    for cell in layout:
        site_name = smap.sites[cell.parent]
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name)
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, model.site_quat[site])
        centre = model.site_pos[site] + rotation.reshape(3, 3) @ np.asarray(cell.offset)
        k = counters[cell.parent]
        counters[cell.parent] += 1
        child = f"{site_name}__{k}"
        spec.body(smap.bodies[cell.parent]).add_site(
            name=child, type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre,
            quat=model.site_quat[site].copy(), size=list(cell.half_size),
            rgba=[0.0, 0.5, 0.0, 0.2],
        )
        spec.add_sensor(name=child.replace("robot0:T_", "robot0:TS_"),
                        type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=child)
        # the parent site stays as a sensorless zone (visualisation only)
    return spec, layout


def parent_index() -> np.ndarray:
    """(n_dense,) index of each dense sensor's parent among the 92 (stored data)."""
    return np.asarray(json.loads(DENSE_MAP_PATH.read_text())["parent"], dtype=int)


def pool_to_parents(dense: np.ndarray) -> np.ndarray:
    """Sum dense readings (..., n_dense) back onto the 92 parents (..., 92)."""
    parents = parent_index()
    out = np.zeros(dense.shape[:-1] + (len(sensors.sensor_map().sensors),))
    np.add.at(out, (..., parents), dense)  # type: ignore[arg-type]
    return out


def layout_json(layout: list[Cell], edge_m: float = CELL_EDGE_M) -> dict[str, Any]:
    """What ``data/dense_map.json`` stores."""
    return {"cell_edge_m": edge_m, "count": len(layout), "paper_count": PAPER_DENSE_COUNT,
            "parent": [c.parent for c in layout],
            "offset_m": [list(c.offset) for c in layout],
            "half_size_m": [list(c.half_size) for c in layout]}


@cache
def _dense_model_cached(xml_path: str, edge_m: float) -> Any:
    spec, _ = build_dense_spec(xml_path, edge_m)
    return spec.compile()


def dense_model(xml_path: str, edge_m: float = CELL_EDGE_M) -> Any:
    """The compiled dense model for the upstream 92-sensor model ``xml_path`` (a fresh
    copy each call; the compile is cached per process). Compiled in memory from the spec:
    writing it back to XML would round the asset's numbers and so change the physics."""
    import copy

    return copy.deepcopy(_dense_model_cached(os.path.abspath(xml_path), edge_m))


@cache
def _dense_class(base: type) -> type:
    """The upstream task class, simulating the dense model instead of its own asset.

    Overrides only the model loading of ``MujocoRobotEnv._initialize_simulation``
    (gymnasium-robotics 1.4.2); everything after it is the upstream sequence.
    """

    def _initialize_simulation(self: Any) -> None:
        self.model = dense_model(self.fullpath)
        self.data = self._mujoco.MjData(self.model)
        self._model_names = self._utils.MujocoModelNames(self.model)
        self.model.vis.global_.offwidth = self.width
        self.model.vis.global_.offheight = self.height
        self._env_setup(initial_qpos=self.initial_qpos)
        self.initial_time = self.data.time
        self.initial_qpos = np.copy(self.data.qpos)
        self.initial_qvel = np.copy(self.data.qvel)

    return type(f"Dense{base.__name__}", (base,),
                {"_initialize_simulation": _initialize_simulation, "__module__": __name__})


def dense_spec(upstream: Any) -> Any:
    """A Gymnasium ``EnvSpec`` like ``upstream`` (a ``…_ContinuousTouchSensors-v1`` spec)
    whose env runs on the dense hand. Its id says ``E6TouchSensors`` (upstream ids with
    ``Dense`` mean dense reward)."""
    from gymnasium.envs.registration import load_env_creator

    entry = upstream.entry_point
    base: type = load_env_creator(entry) if isinstance(entry, str) else entry  # type: ignore[assignment]
    creator: Callable[..., Any] = _dense_class(base)
    return dataclasses.replace(
        upstream, id=upstream.id.replace("ContinuousTouchSensors", "E6TouchSensors"),
        entry_point=creator,
    )

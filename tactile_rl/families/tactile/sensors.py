"""The 92 touch sensors of the upstream Shadow-hand asset: sites, groups, neighbours, names.

Paper §2.2, Table 2 (92 sensors in 16 areas) and Table 8 (sensor names). Everything here
is derived from the compiled MuJoCo model by :func:`derive_sensor_map` and stored as data
(``data/sensor_map.json``, ``data/paper_names.csv``, written by
``studies/tactile_sensor_maps.py``); the environments read the stored data, and
``tests/families/tactile/test_sensors.py`` checks that the stored data still equals what
the installed asset gives.

Order: index ``i`` is the ``i``-th touch value of the upstream observation (sensor order
of ``shared_touch_sensors_92.xml``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

DATA_DIR = Path(__file__).parent / "data"
MAP_PATH = DATA_DIR / "sensor_map.json"
NAMES_PATH = DATA_DIR / "paper_names.csv"

TOUCH_TOLERANCE_M = 1e-4
"""Two sites "touch" when their volumes are at most this far apart (m): the asset's boxes
share faces and edges up to rounding of their positions (0.1 mm, far below any site size)."""

DIGITS = {"ff": "IF", "mf": "MF", "rf": "RF", "lf": "LF", "th": "TH"}
"""Asset digit prefix → the paper's abbreviation (forefinger = index finger)."""
PHALANXES = {"proximal": "PP", "middle": "MP", "tip": "DP"}
"""Asset phalanx word (site names) → the paper's abbreviation (``tip`` = distal phalanx)."""
POSITIONS = {
    "front_left_bottom": "FLB", "front_right_bottom": "FRB", "front_left_top": "FLT",
    "front_right_top": "FRT", "front_left": "FL", "front_right": "FR", "back_left": "BL",
    "back_right": "BR", "tip": "Tip",
}
"""Asset site position → the paper's abbreviation (Table 8 legend)."""
PALM_BODIES = ("robot0:palm", "robot0:lfmetacarpal")
"""Bodies whose sites form the palm group (Table 2: palm 9 = the palm body's 8 + the
little finger's metacarpal)."""


@dataclass(frozen=True)
class SensorMap:
    """The stored sensor data; every list is indexed by the 92 touch values' order."""

    sensors: tuple[str, ...]
    """MuJoCo touch-sensor names (``robot0:TS_…``)."""
    sites: tuple[str, ...]
    """The sites that give each sensor its zone (``robot0:T_…``)."""
    bodies: tuple[str, ...]
    """Body each site is attached to."""
    groups: tuple[str, ...]
    """The 16 areas of Table 2, in order: palm, then each digit's phalanxes."""
    group_of: tuple[int, ...]
    """Index into ``groups`` of each sensor."""
    neighbours: tuple[tuple[int, ...], ...]
    """Sensors of the same group whose volumes touch (E3's neighbour graph)."""
    paper_names: tuple[str, ...]
    """Table 8's name of each sensor."""

    def to_json(self) -> dict[str, Any]:
        return {
            "sensors": list(self.sensors), "sites": list(self.sites),
            "bodies": list(self.bodies), "groups": list(self.groups),
            "group_of": list(self.group_of),
            "neighbours": [list(n) for n in self.neighbours],
            "paper_names": list(self.paper_names),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SensorMap:
        return cls(
            sensors=tuple(data["sensors"]), sites=tuple(data["sites"]),
            bodies=tuple(data["bodies"]), groups=tuple(data["groups"]),
            group_of=tuple(int(g) for g in data["group_of"]),
            neighbours=tuple(tuple(int(j) for j in n) for n in data["neighbours"]),
            paper_names=tuple(data["paper_names"]),
        )


# --- reading the stored data -----------------------------------------------------------------


@cache
def sensor_map() -> SensorMap:
    """The stored map (``data/sensor_map.json``)."""
    return SensorMap.from_json(json.loads(MAP_PATH.read_text()))


@cache
def group_matrix() -> np.ndarray:
    """(16, 92) 0/1 matrix: row ``g`` marks the sensors of group ``g`` (E5 pooling)."""
    smap = sensor_map()
    matrix = np.zeros((len(smap.groups), len(smap.sensors)))
    matrix[list(smap.group_of), np.arange(len(smap.sensors))] = 1.0
    matrix.setflags(write=False)
    return matrix


@cache
def neighbour_matrix() -> np.ndarray:
    """(92, 92) symmetric 0/1 adjacency of the neighbour graph, zero diagonal."""
    smap = sensor_map()
    n = len(smap.sensors)
    adjacency = np.zeros((n, n))
    for i, nbrs in enumerate(smap.neighbours):
        adjacency[i, list(nbrs)] = 1.0
    adjacency.setflags(write=False)
    return adjacency


@cache
def spread_matrix(spread: float) -> np.ndarray:
    """(92, 92) matrix ``S`` with ``S @ v`` the E3 smoothing (§3): sensor ``j`` keeps
    ``(1 - spread) v_j`` and each of its ``n_j`` neighbours receives ``spread v_j / n_j``;
    a sensor without neighbours keeps ``v_j``. Columns sum to 1 (the total is preserved)."""
    adjacency = neighbour_matrix()
    degree = adjacency.sum(axis=0)
    has = degree > 0
    matrix = np.diag(np.where(has, 1.0 - spread, 1.0))
    matrix += adjacency * np.where(has, spread / np.maximum(degree, 1.0), 0.0)[None, :]
    matrix.setflags(write=False)
    return matrix


@cache
def spread_edges(spread: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The E3 smoothing of :func:`spread_matrix` as ``(keep, source, target, share)``:
    ``out = keep * v``, then ``share[e] * v[source[e]]`` is added to ``out[target[e]]``
    for every directed edge ``e`` — the same result without a dense 92 × 92 product."""
    matrix = spread_matrix(spread)
    keep = np.diag(matrix).copy()
    off = matrix - np.diag(keep)
    target, source = np.nonzero(off)
    arrays = (keep, source, target, off[target, source].copy())
    for array in arrays:
        array.setflags(write=False)
    return arrays


def paper_name_table() -> list[dict[str, str]]:
    """Rows of ``data/paper_names.csv``: ``index, paper_name, sensor, site, group``."""
    with NAMES_PATH.open(newline="") as handle:
        return list(csv.DictReader(handle))


# --- deriving the data from the compiled model ----------------------------------------------


def _site_geometry(model: Any, data: Any, site: int) -> tuple[np.ndarray, np.ndarray, int,
                                                                 np.ndarray]:
    """World position, rotation (3×3), MuJoCo type and size of a site at ``data``'s pose."""
    return (data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy(),
            int(model.site_type[site]), model.site_size[site].copy())


def _boxes_touch(c1: np.ndarray, r1: np.ndarray, h1: np.ndarray, c2: np.ndarray,
                 r2: np.ndarray, h2: np.ndarray, tol: float) -> bool:
    """Separating-axis test of two oriented boxes (centres, rotation columns = axes,
    half-sizes), each grown by ``tol / 2``: True when no axis separates them."""
    h1, h2 = h1 + tol / 2, h2 + tol / 2
    axes = [r1[:, i] for i in range(3)] + [r2[:, i] for i in range(3)]
    axes += [np.cross(r1[:, i], r2[:, j]) for i in range(3) for j in range(3)]
    d = c2 - c1
    for axis in axes:
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            continue
        axis = axis / norm
        reach1 = np.sum(h1 * np.abs(r1.T @ axis))
        reach2 = np.sum(h2 * np.abs(r2.T @ axis))
        if abs(d @ axis) > reach1 + reach2:
            return False
    return True


def _sphere_box_distance(centre: np.ndarray, radius: float, c: np.ndarray, r: np.ndarray,
                         h: np.ndarray) -> float:
    local = r.T @ (centre - c)
    nearest = np.clip(local, -h, h)
    return float(np.linalg.norm(local - nearest) - radius)


def volumes_touch(a: tuple[np.ndarray, np.ndarray, int, np.ndarray],
                  b: tuple[np.ndarray, np.ndarray, int, np.ndarray],
                  tol: float = TOUCH_TOLERANCE_M) -> bool:
    """Whether two box / sphere site volumes overlap or touch (within ``tol`` m)."""
    import mujoco

    box, sphere = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE)
    (ca, ra, ta, sa), (cb, rb, tb, sb) = a, b
    if ta == box and tb == box:
        return _boxes_touch(ca, ra, sa, cb, rb, sb, tol)
    if ta == sphere and tb == sphere:
        return float(np.linalg.norm(ca - cb) - sa[0] - sb[0]) <= tol
    if ta == sphere and tb == box:
        return _sphere_box_distance(ca, sa[0], cb, rb, sb) <= tol
    if ta == box and tb == sphere:
        return _sphere_box_distance(cb, sb[0], ca, ra, sa) <= tol
    raise ValueError(f"site types {ta}, {tb}: only boxes and spheres are expected")


def _paper_name(site: str, palm_index: int | None) -> str:
    """Table 8's name for an asset site (``robot0:T_ffproximal_back_left`` → ``IF PP BL``)."""
    stem = site.removeprefix("robot0:T_")
    if stem.startswith("palm_"):
        return f"Palm {palm_index}"
    if stem == "lfmetacarpal_front":
        return "LF M F"
    digit, rest = DIGITS[stem[:2]], stem[2:]
    phalanx_word, position = rest.split("_", 1)
    return f"{digit} {PHALANXES[phalanx_word]} {POSITIONS[position]}"


def _group_name(body: str) -> str:
    if body in PALM_BODIES:
        return "Palm"
    stem = body.removeprefix("robot0:")
    phalanx = {"proximal": "PP", "middle": "MP", "distal": "DP"}[stem[2:]]
    return f"{DIGITS[stem[:2]]} {phalanx}"


def derive_sensor_map(model: Any, data: Any) -> SensorMap:
    """Derive the whole map from a compiled touch-sensor hand (``model``, ``data`` at the
    model's default pose, after ``mj_forward``): the touch sensors in observation order,
    their sites and bodies, the 16 groups (one per body, the palm joined with the
    metacarpal), the neighbour graph (same group, volumes touch) and the paper's names."""
    import mujoco

    sensors: list[str] = []
    sites: list[str] = []
    site_ids: list[int] = []
    bodies: list[str] = []
    for sid in range(model.nsensor):
        if int(model.sensor_type[sid]) != int(mujoco.mjtSensor.mjSENS_TOUCH):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, sid)
        if not name.startswith("robot0:TS_"):
            continue
        site = int(model.sensor_objid[sid])
        sensors.append(name)
        site_ids.append(site)
        sites.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, site))
        bodies.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY,
                                        int(model.site_bodyid[site])))
    group_names = [_group_name(b) for b in bodies]
    groups = list(dict.fromkeys(group_names))  # palm first, then digits in asset order
    group_of = [groups.index(g) for g in group_names]
    geometry = [_site_geometry(model, data, s) for s in site_ids]
    neighbours: list[tuple[int, ...]] = []
    for i in range(len(sensors)):
        neighbours.append(tuple(
            j for j in range(len(sensors))
            if j != i and group_of[j] == group_of[i] and volumes_touch(geometry[i], geometry[j])
        ))
    palm_counter = 0
    names: list[str] = []
    for site_name in sites:
        if site_name.removeprefix("robot0:T_").startswith("palm_"):
            names.append(_paper_name(site_name, palm_counter))
            palm_counter += 1
        else:
            names.append(_paper_name(site_name, None))
    return SensorMap(tuple(sensors), tuple(sites), tuple(bodies), tuple(groups),
                     tuple(group_of), tuple(neighbours), tuple(names))

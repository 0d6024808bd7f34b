"""The simulated haptic testbed: a pinch grasp following a zipper (a Gymnasium environment).

Paper: ``shared/papers/contour-following-cmab.txt``. The paper ran on a WAM arm with a
BioTac; this is a documented simulation (``docs/contour.md``). Conventions:

* Image frame of the bag: x to the right, y up; closing the bag travels toward −x, the
  180° move. Move angles are measured counter-clockwise from +x, so 135° and 155° move the
  fingertip up and along, 225° down and along, 270° straight down (paper Fig. 4b).
* The fingers point down at the zipper: distal = down. Distally directed moves (225°,
  270°) press harder on the round fingertip and risk squeezing the contour out (§2.4).
* The state is the contour's offset along the finger's centre line relative to the
  fingernail centre (mm), positive = the contour sits higher on the pad (proximal).
  Labels (§2.6.1): high > 0, center (−2.5, 0], low ≤ −2.5. Moving the fingertip up lowers
  the offset, so high → an upward move (155°), low → a downward move (225°/270°).
* The pad holds the contour for offsets in (``PAD_DISTAL_MM``, ``PAD_PROXIMAL_MM``); outside
  it the grasp is lost.

A move of 7.5 mm at angle θ: the fingertip moves (−7.5 cos θ along the contour, 7.5 sin θ
up); the contour's rest shape y_z(s) changes under the fingertip; the pad drags the contour
by a random fraction κ of the perpendicular move (stick-slip under kinetic friction, more
for compliant contours and harder presses), part of which springs back each action; a
random relative slip is added. ``offset = y_z(s) + drag − y_finger``.

The dynamics are vectorised over a batch of independent trials (``_Trials``): the env is a
batch of one, ``sample_dataset`` runs hundreds of random-exploration trials at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from tactile_rl.families.contour import sensor
from tactile_rl.families.contour.contours import CONTOURS, ContourSpec, get_contour
from tactile_rl.families.contour.paper import ACTIONS_DEG
from tactile_rl.families.contour.paper import STATES as STATE_NAMES

__all__ = [
    "ACTIONS_DEG",
    "MODEL_VERSION",
    "CONTOURS",
    "ContourFollowingEnv",
    "ContourSpec",
    "STATE_NAMES",
    "label_from_offset",
    "labels_from_offsets",
    "pressure_traces",
    "sample_dataset",
]

MODEL_VERSION = 3
"""Bumped whenever the testbed or sensor model changes what it simulates: cached
classifiers (``classifier.load_or_train``) are keyed by it."""

# --------------------------------------------------------------------------- states and actions

# STATE_NAMES (index order of the classifier's states, Fig. 4a) and ACTIONS_DEG (the five
# moves, Fig. 4b) are the paper's, defined once in ``paper.py``.
HIGH_ABOVE_MM = 0.0
"""Offsets above this are "high" (§2.6.1)."""
LOW_AT_OR_BELOW_MM = -2.5
"""Offsets at or below this are "low" (§2.6.1); in between is "center"."""
MOVE_MM = 7.5
"""Length of every move: 0.75 cm (§2.4)."""
PAD_PROXIMAL_MM = 7.0
"""Largest offset the pad still holds: beyond it the contour leaves the pad proximally."""
PAD_DISTAL_MM = -9.5
"""Smallest offset the pad still holds: below it the contour slips off the fingertip."""
DISTAL_FORCE_GAIN = 0.8
"""Normal force of a move, relative to grip force, is 1 + this × its downward (distal)
component: the round fingertip wedges into the contour on distal moves (§2.4)."""
PROXIMAL_SLIP_GAIN = 0.0
"""Extra slip of proximally directed moves (up, away from the fingertip): the relative slip's
σ is × (1 + this × max(0, sin θ)²), the hypothesis that a steep pull up unloads the pinch
and slips more at 135° than at 155° (issue 10, gap 1). 0: not part of the model —
``studies/contour_proximal_sweep.py`` measured it and it did not make 155° win (see
``docs/contour.md``, "Calibration")."""
PROXIMAL_LIFT = 0.0
"""Extra drag of proximally directed moves: the mean drag fraction κ is × (1 + this ×
max(0, sin θ)²), the hypothesis that a steep pull up lifts the limp zipper with the pad, so
135° corrects less than its 5.3 mm rise. 0: not part of the model, measured like
``PROXIMAL_SLIP_GAIN``."""
REFERENCE_FRICTION = 0.8
"""Friction at which ``ContourSpec.compliance`` is stated (silicone skin on PE film)."""
DRAG_NOISE = 0.15
"""σ of the per-move drag fraction κ around its mean (stick-slip variability)."""
ALONG_SLIP = (0.85, 1.0)
"""Uniform range of the fraction of the along-contour move that becomes progress (the
rest drags the contour along)."""
SQUEEZE_BASE = 0.1
"""Squeeze-out probability of a move without distal component, relative to a fully
distal move at grip force (× ``ContourSpec.squeeze_hazard``)."""
GRASP_OFFSET_MM = -1.25
"""Mean offset at which the grasp is made (the middle of the center band)."""
GRASP_SPREAD_MM = 1.2
"""σ of the grasp offset (placement by hand / by the arm, §2.6.2)."""
PLACEMENT_SLOPE_DEG = 1.0
"""σ of the contour's slope at placement, per trial."""
BOW_COMPONENTS = 3
"""Random sinusoidal bends making up a contour's waviness."""
BOW_WAVELENGTH_MM = (50.0, 150.0)
"""Uniform range of the bends' wavelengths."""
SHEAR_SLIDE_MM = (1.5, 3.0)
"""Relative slides (along the finger axis, along the contour) at which skin shear
saturates: tanh(slide / scale)."""
ROUND_SHEAR = 0.5
"""Round contours roll rather than slide: they load this fraction of the skin shear."""
GRASP_RETRIES = 20
"""A grasp whose first 180° move already loses the contour is made again."""


def label_from_offset(offset_mm: float) -> int:
    """Index into ``STATE_NAMES`` of a contour offset (mm), the paper's thresholds (§2.6.1):
    high > 0, center (−2.5, 0], low ≤ −2.5."""
    if offset_mm > HIGH_ABOVE_MM:
        return 0
    if offset_mm > LOW_AT_OR_BELOW_MM:
        return 1
    return 2


def labels_from_offsets(offset_mm: np.ndarray) -> np.ndarray:
    """Vectorised ``label_from_offset``: int64 array of the same shape."""
    o = np.asarray(offset_mm)
    return np.where(o > HIGH_ABOVE_MM, 0, np.where(o > LOW_AT_OR_BELOW_MM, 1, 2)).astype(np.int64)


# --------------------------------------------------------------------------- batched dynamics


@dataclass
class _MoveResult:
    features: np.ndarray
    offset: np.ndarray
    lost: np.ndarray
    closed: np.ndarray
    progress: np.ndarray
    force: np.ndarray
    disp_start: np.ndarray
    disp_end: np.ndarray
    z_base: np.ndarray
    z_post: np.ndarray
    noise: np.ndarray


class _Trials:
    """``size`` independent trials on one contour and one sensor, advanced together.

    Per lane: progress along the contour ``s`` (mm), fingertip height ``y_f``, drag
    displacement of the contour ``drag``, the contour's shape (slope, bends, sag), the skin's
    shear state ``shear_rest`` [19] and the settled readings ``z_rest`` [19] that the next
    action's baseline will see."""

    def __init__(
        self,
        spec: ContourSpec,
        state: sensor.SensorState,
        zipper_angle_deg: float,
        size: int,
    ) -> None:
        self.spec = spec
        self.sensor = state
        self.zipper_angle_deg = float(zipper_angle_deg)
        self.size = size
        n = size
        self.s = np.zeros(n)
        self.y_f = np.zeros(n)
        self.drag = np.zeros(n)
        self.offset = np.zeros(n)
        self.tan_slope = np.zeros(n)
        self.bow_amp = np.zeros((n, BOW_COMPONENTS))
        self.bow_k = np.ones((n, BOW_COMPONENTS))
        self.bow_phase = np.zeros((n, BOW_COMPONENTS))
        self.shear_rest = np.zeros((n, sensor.N_ELECTRODES))
        self.z_rest = np.zeros((n, sensor.N_ELECTRODES))
        self.disp_rest = np.zeros((n, sensor.N_ELECTRODES))

    # --- the contour's rest shape

    def contour_y(self, idx: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Height (mm) of the contour at progress ``s`` [k] for lanes ``idx`` [k]."""
        k, ph, a = self.bow_k[idx], self.bow_phase[idx], self.bow_amp[idx]
        bends = np.sum(a * (np.sin(k * s[:, None] + ph) - np.sin(ph)), axis=1)
        sag = self.spec.sag_mm * (s / self.spec.length_mm) ** 2
        return s * self.tan_slope[idx] + bends - sag

    def contour_slope(self, idx: np.ndarray, s: np.ndarray) -> np.ndarray:
        """dy/ds of the contour at ``s`` for lanes ``idx``."""
        k, ph, a = self.bow_k[idx], self.bow_phase[idx], self.bow_amp[idx]
        bends = np.sum(a * k * np.cos(k * s[:, None] + ph), axis=1)
        sag = 2.0 * self.spec.sag_mm * s / self.spec.length_mm**2
        return self.tan_slope[idx] + bends - sag

    # --- grasp

    def reset(self, idx: np.ndarray, rng: np.random.Generator) -> _MoveResult:
        """New grasp in lanes ``idx`` and the first 180° move (§2.6.2); a grasp lost on
        that move is made again (up to ``GRASP_RETRIES`` times)."""
        idx = np.asarray(idx, dtype=np.int64)
        result = self._grasp_and_first_move(idx, rng)
        for _ in range(GRASP_RETRIES):
            again = result.lost.copy()
            if not again.any():
                break
            sub = self._grasp_and_first_move(idx[again], rng)
            for name in (
                "features",
                "offset",
                "lost",
                "closed",
                "progress",
                "force",
                "disp_start",
                "disp_end",
                "z_base",
                "z_post",
                "noise",
            ):
                getattr(result, name)[again] = getattr(sub, name)
        return result

    def _grasp_and_first_move(self, idx: np.ndarray, rng: np.random.Generator) -> _MoveResult:
        spec, k = self.spec, len(idx)
        sign = np.where(rng.random(k) < 0.5, -1.0, 1.0) if spec.random_slope_sign else 1.0
        slope_deg = (
            spec.slope_deg * sign
            + self.zipper_angle_deg
            + PLACEMENT_SLOPE_DEG * rng.standard_normal(k)
        )
        self.tan_slope[idx] = np.tan(np.deg2rad(slope_deg))
        self.bow_amp[idx] = (
            spec.waviness_mm / np.sqrt(BOW_COMPONENTS) * rng.standard_normal((k, BOW_COMPONENTS))
        )
        self.bow_k[idx] = 2 * np.pi / rng.uniform(*BOW_WAVELENGTH_MM, size=(k, BOW_COMPONENTS))
        self.bow_phase[idx] = rng.uniform(0, 2 * np.pi, size=(k, BOW_COMPONENTS))
        offset0 = np.clip(
            GRASP_OFFSET_MM + GRASP_SPREAD_MM * rng.standard_normal(k),
            LOW_AT_OR_BELOW_MM - 2.0,
            HIGH_ABOVE_MM + 2.0,
        )
        self.s[idx] = 0.0
        self.drag[idx] = 0.0
        self.y_f[idx] = -offset0  # contour_y(0) = 0
        self.offset[idx] = offset0
        disp = self._contact_displacement(idx, offset0, np.ones(k, dtype=bool), rng)
        self.shear_rest[idx] = 0.0
        self.disp_rest[idx] = disp
        self.z_rest[idx] = sensor.impedance(self.sensor, disp)
        return self.move(idx, np.full(k, 180.0), rng)

    def _contact_displacement(
        self, idx: np.ndarray, offset: np.ndarray, contact: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        p = self.sensor.params
        k = len(idx)
        tilt = np.arctan(self.contour_slope(idx, self.s[idx])) + np.deg2rad(
            p.tilt_noise_deg
        ) * rng.standard_normal(k)
        depth = self.spec.indentation_mm * np.exp(p.depth_noise * rng.standard_normal(k))
        self._tilt = tilt
        return sensor.skin_displacement(
            self.sensor,
            contact,
            sensor.contact_x_mm(self.sensor, offset),
            tilt,
            depth,
            np.full(k, self.spec.contact_width_mm),
        )

    # --- one move

    def move(self, idx: np.ndarray, angle_deg: np.ndarray, rng: np.random.Generator) -> _MoveResult:
        """Move lanes ``idx`` by 7.5 mm at ``angle_deg`` [k]; returns the classifier feature,
        the new offset and the outcome."""
        spec, st, p = self.spec, self.sensor, self.sensor.params
        k = len(idx)
        th = np.deg2rad(angle_deg)
        c, sn = np.cos(th), np.sin(th)
        distal = np.maximum(0.0, -sn)
        force = 1.0 + DISTAL_FORCE_GAIN * distal
        mu_rel = spec.friction / REFERENCE_FRICTION
        proximal = np.maximum(0.0, sn)
        kappa = np.clip(
            spec.compliance * np.sqrt(mu_rel * force) * (1.0 + PROXIMAL_LIFT * proximal**2)
            + DRAG_NOISE * rng.standard_normal(k),
            0.0,
            0.95,
        )
        dy = MOVE_MM * sn
        ds = np.maximum(0.0, -MOVE_MM * c) * rng.uniform(*ALONG_SLIP, size=k)
        slip = (
            spec.slip_noise_mm
            * np.sqrt(force)
            * (1.0 + PROXIMAL_SLIP_GAIN * proximal**2)
            * rng.standard_normal(k)
        )

        old_offset = self.offset[idx]
        drag = (1.0 - spec.spring_back) * self.drag[idx] + kappa * dy
        y_f = self.y_f[idx] + dy + slip
        s_new = self.s[idx] + ds
        self.s[idx], self.drag[idx], self.y_f[idx] = s_new, drag, y_f
        offset = self.contour_y(idx, s_new) + drag - y_f
        self.offset[idx] = offset

        hazard = (
            spec.squeeze_hazard
            * (SQUEEZE_BASE + distal * force)
            * (1.0 + np.maximum(0.0, LOW_AT_OR_BELOW_MM - offset) / 2.0)
        )
        lost = (offset > PAD_PROXIMAL_MM) | (offset < PAD_DISTAL_MM) | (rng.random(k) < hazard)
        closed = ~lost & (s_new >= spec.length_mm)
        contact = ~lost

        # --- the skin: indentation at the new contact line, shear loaded by the slide
        disp = self._contact_displacement(idx, offset, contact, rng)
        shear_scale = mu_rel * force * (ROUND_SHEAR if spec.round else 1.0)
        tau_axis = shear_scale * np.tanh((offset - old_offset) / SHEAR_SLIDE_MM[0])
        tau_cross = shear_scale * np.tanh(ds / SHEAR_SLIDE_MM[1])
        x_c = sensor.contact_x_mm(st, offset)
        shear_new = sensor.shear_field(st, x_c, self._tilt, tau_axis, tau_cross)
        shear_post = (p.strain_carry * self.shear_rest[idx] + shear_new) * contact[:, None]
        settle = 1.0 + p.settle_noise * rng.standard_normal((k, sensor.N_ELECTRODES))
        z_base = self.z_rest[idx]
        z_post = sensor.impedance(st, disp + shear_post) * settle
        noise = sensor.window_noise(st, rng, k)
        features = sensor.action_features(z_base, z_post, noise)
        disp_start = self.disp_rest[idx] + self.shear_rest[idx]

        self.shear_rest[idx] = p.strain_rest * shear_post
        self.disp_rest[idx] = disp
        self.z_rest[idx] = sensor.impedance(st, disp + self.shear_rest[idx]) * settle
        return _MoveResult(
            features=features,
            offset=offset.copy(),
            lost=lost,
            closed=closed,
            progress=s_new.copy(),
            force=force,
            disp_start=disp_start,
            disp_end=disp + shear_post,
            z_base=z_base,
            z_post=z_post,
            noise=noise,
        )


# --------------------------------------------------------------------------- the environment


class ContourFollowingEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Close a ziplock bag by touch (paper §2.1–2.6).

    Observation: the classifier's 19-vector (float32, unit L2 norm, §2.6.2). Action: index
    into ``ACTIONS_DEG``. Reward: +1 if the ground-truth label after the move is center,
    else 0 (§2.4). Terminated at closure (progress reaches the contour's length) or loss of
    grasp; truncated only when ``max_actions`` is set and reached.

    ``contour``: a key of ``CONTOURS``. ``day``: day of the sensor-drift model (0 = the
    classifier's training day, 84 = the paper's learning day). ``zipper_angle_deg``: the
    contour's placement angle relative to the horizontal, rising along the travel.
    ``record_signals``: put the raw traces of each action in ``info["signals"]``.
    ``sensor_seed``: which simulated BioTac (one sensor throughout the paper; keep 0).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        contour: str = "industrial_bag",
        day: float = 0.0,
        zipper_angle_deg: float = 0.0,
        record_signals: bool = False,
        *,
        max_actions: int | None = None,
        sensor_seed: int = 0,
    ) -> None:
        super().__init__()
        self.contour_spec = get_contour(contour)
        self.contour = contour
        self.day = float(day)
        self.zipper_angle_deg = float(zipper_angle_deg)
        self.record_signals = record_signals
        self.max_actions = max_actions
        self.sensor_state = sensor.sensor_state(day, sensor_seed)
        self.observation_space = spaces.Box(
            0.0, 1.0, shape=(sensor.N_ELECTRODES,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(len(ACTIONS_DEG))
        self._trials = _Trials(self.contour_spec, self.sensor_state, self.zipper_angle_deg, 1)
        self._lane = np.zeros(1, dtype=np.int64)
        self._actions = 0
        self._done = True
        self._trace_rng = np.random.default_rng(0)

    def _info(self, r: _MoveResult, angle: float) -> dict[str, Any]:
        offset = float(r.offset[0])
        info: dict[str, Any] = {
            "offset_mm": offset,
            "label": label_from_offset(offset),
            "closed": bool(r.closed[0]),
            "lost": bool(r.lost[0]),
            "progress_mm": float(r.progress[0]),
            "actions": self._actions,
            "angle_deg": angle,
        }
        if self.record_signals:
            traces = sensor.action_traces(
                self.sensor_state,
                self._trace_rng,
                noise=r.noise[0],
                z_base=r.z_base[0],
                z_post=r.z_post[0],
                disp_start=r.disp_start[0],
                disp_end=r.disp_end[0],
                force_peak=float(r.force[0]),
                friction=self.contour_spec.friction,
                contact_end=not bool(r.lost[0]),
            )
            info["signals"] = traces.as_dict()
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new grasp and the first 180° move (§2.6.2); that move is not counted."""
        super().reset(seed=seed)
        # Traces draw from their own stream, so recording them leaves the trial unchanged.
        self._trace_rng = np.random.default_rng(int(self.np_random.integers(2**62)))
        r = self._trials.reset(self._lane, self.np_random)
        self._actions = 0
        self._done = False
        return r.features[0], self._info(r, 180.0)

    def step(
        self, action: int | np.integer
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < len(ACTIONS_DEG):
            raise ValueError(
                f"action must be an index 0–{len(ACTIONS_DEG) - 1} into ACTIONS_DEG, got {action!r}"
            )
        return self.step_angle(float(ACTIONS_DEG[a]))

    def step_angle(self, angle_deg: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One 7.5 mm move at any angle (degrees, counter-clockwise from +x; 180° runs along
        the zipper), outside the five-move action space: the straight-line baseline's
        fingertip trajectory (§4.3.1). Returns what ``step`` returns."""
        if self._done:
            raise RuntimeError("step() after the trial ended: call reset() first")
        angle = float(angle_deg)
        r = self._trials.move(self._lane, np.array([angle]), self.np_random)
        self._actions += 1
        info = self._info(r, angle)
        reward = 1.0 if info["label"] == 1 and not info["lost"] else 0.0
        terminated = info["closed"] or info["lost"]
        truncated = (
            not terminated and self.max_actions is not None and self._actions >= self.max_actions
        )
        self._done = terminated or truncated
        return r.features[0], reward, terminated, truncated, info


# --------------------------------------------------------------------------- labelled data


def sample_dataset(
    n: int,
    seed: int,
    contour: str = "industrial_bag",
    day: float = 0.0,
    *,
    sensor_seed: int = 0,
    lanes: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` labelled samples from random exploration (paper §2.6: 8,000 samples).

    Trials of uniformly random moves, ``lanes`` at a time; every move that keeps the contour
    on the pad gives one sample (the first 180° move of each grasp included); moves that
    lose it are excluded, as in the paper (§2.6.1). Returns X [n, 19] float32 and labels
    y [n] int64 (index into ``STATE_NAMES``)."""
    rng = np.random.default_rng(seed)
    lanes = max(1, min(lanes, n))
    trials = _Trials(get_contour(contour), sensor.sensor_state(day, sensor_seed), 0.0, lanes)
    all_lanes = np.arange(lanes)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    have = 0
    r = trials.reset(all_lanes, rng)
    while True:
        keep = ~r.lost
        xs.append(r.features[keep])
        ys.append(labels_from_offsets(r.offset[keep]))
        have += int(keep.sum())
        if have >= n:
            break
        done = r.lost | r.closed
        actions = rng.integers(0, len(ACTIONS_DEG), size=lanes)
        r = trials.move(all_lanes, np.asarray(ACTIONS_DEG, dtype=float)[actions], rng)
        if done.any():
            # Lanes whose trial ended get a new grasp instead of the move just drawn.
            fresh = trials.reset(all_lanes[done], rng)
            for name in ("features", "offset", "lost"):
                getattr(r, name)[done] = getattr(fresh, name)
    return np.concatenate(xs)[:n], np.concatenate(ys)[:n]


def pressure_traces(
    action: int = 2,
    *,
    contour: str = "industrial_bag",
    seed: int = 0,
    day: float = 0.0,
    warmup_actions: int = 3,
) -> dict[str, Any]:
    """Raw signals of one representative action, for the paper's Fig. 6.

    A grasp, ``warmup_actions`` 180° moves, then ``action`` (index into ``ACTIONS_DEG``).
    Returns ``electrodes`` [150, 19] (100 Hz), ``pressure_dc`` [150] (100 Hz),
    ``pressure_ac`` [3300] (2,200 Hz), ``t_100hz_s``, ``t_2200hz_s``, ``features`` [19] (the
    classifier input of that action), ``offset_mm`` and ``label``."""
    env = ContourFollowingEnv(contour, day=day, record_signals=True)
    for attempt in range(100):
        env.reset(seed=seed + attempt)
        ok = True
        for _ in range(warmup_actions):
            _, _, term, _, _ = env.step(2)
            if term:
                ok = False
                break
        if not ok:
            continue
        obs, _, term, _, info = env.step(action)
        if not info["lost"]:
            out: dict[str, Any] = dict(info["signals"])
            out.update(features=obs, offset_mm=info["offset_mm"], label=info["label"])
            return out
    raise RuntimeError("no grasp survived the representative action in 100 attempts")

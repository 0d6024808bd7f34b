"""Reward functions and success criteria of the four curriculum phases.

Paper: ``shared/papers/sensor-curricula.txt``, Methods → Reward Functions and
Table 3. Every reward function is pure: it takes one frozen :class:`RewardInputs`
(what the env measured after the step) and returns a :class:`StepReward`
``(reward, terms, success_step, terminate)``:

- ``reward`` — the scalar the agent receives (the sum of ``terms``);
- ``terms`` — every term of the paper's formula by name, active or not (an inactive
  gated term reads 0.0), so reward shaping can be inspected step by step;
- ``success_step`` — this step meets the phase's per-step success condition;
- ``terminate`` — this step's state alone ends the episode (the Grasp drop).

What needs memory across steps — the consecutive-step success counters, the
Phase-3 one-time lift bonus and the previous cube-to-destination distance of the
transport potential — lives in :class:`PhaseTracker`, one per episode. The env
builds a :class:`RewardInputs` each step and calls ``tracker.step(inputs)``.

:data:`PHASE_TABLE` (phase id → :class:`PhaseSpec`) is what the env reads:
reward function, episode length, success rule and whether success ends the
episode. Phase ids are those of ``settings.PHASES``.

Units: metres, radians, metres per second. Distances are measured from the grasp
point ``x_grasp``, the middle of the two finger pads. Where the paper leaves a
value out, the constant says so in its docstring ("not in the paper").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

# ---------------------------------------------------------------------------
# Constants (paper symbol in each docstring)
# ---------------------------------------------------------------------------

HALF_PI = math.pi / 2

ACTION_MAGNITUDE_WEIGHT = 0.005
"""R_action: weight of ``‖a‖²`` (``-0.005‖a‖²``)."""
ACTION_SMOOTHNESS_WEIGHT = 0.05
"""R_action: weight of ``‖a − a_prev‖²`` (``-0.05‖a − a_prev‖²``)."""

D_MAX_M = 0.5
"""Reach d_max: the distance that scales the continuous distance penalty ``-d/d_max`` (m)."""
DELTA_BONUS_M = 0.10
"""Reach δ_bonus: radius inside which the proximity bonus ``max(0, 1 − d/δ_bonus)`` is positive (m)."""
DELTA_SUCC_M = 0.05
"""Reach δ_succ: success radius; also the radius of the flat +5 (m)."""
REACH_SUCCESS_BONUS = 5.0
"""Reach: the flat ``5·1[d < δ_succ]``."""
W_V = 5.0
"""Reach-Hold w_v: weight of the end-effector movement penalty ``-w_v‖Δx_EE‖`` (per m moved in one control step)."""
CONTROL_HZ = 24.0
"""Control rate: 240 Hz physics, 10 sub-steps per action (paper, Simulation Setup)."""
HOLD_PENALTY_SCALE: dict[str, float] = {"displacement": 1.0, "velocity": CONTROL_HZ}
"""How ``‖Δx_EE‖`` in the Reach-Hold penalty is read (``CurriculaSettings.hold_penalty``):
``displacement``, metres moved in one control step (the formula as printed); ``velocity``,
metres per second (24 × as strong)."""

C_T = 0.3
"""Grasp / Pick-and-Place c_t: time penalty per step."""
W_D = 2.0
"""Grasp / Pick-and-Place w_d: weight of the approach penalty ``-w_d·d_cube`` (per m)."""
W_G = 1.0
"""Grasp / Pick-and-Place w_g: weight of the proximity-gated grip shaping."""
RHO_M = 0.05
"""Grasp / Pick-and-Place ρ: radius of the grip-shaping proximity gate (m)."""
R_G = 5.0
"""Grasp / Pick-and-Place r_g: reward of a valid grasp ``r_g·G``."""
THETA_CLOSE_RAD = 1.0
"""θ_close: the gripper angle below which the gripper counts as at least partly closed (rad; 0 closed, π/2 open)."""
W_LIFT_GRASP = 500.0
"""Grasp w_ℓ: weight of ``clip(ℓ, 0, 0.10)`` (per m)."""
LIFT_CLIP_M = 0.10
"""Upper clip of the lift in the lift terms, ``clip(ℓ, 0, 0.10)`` (m)."""
LIFT_GATE_M = 0.005
"""Lift gate ``ℓ > 0.005``: the lift terms are off below it (m)."""
DROP_M = 0.02
"""Grasp drop: the cube falling more than this below its spawn Z switches the reward and ends the episode (m)."""
GRASP_SUCCESS_LIFT_M = 0.05
"""Grasp success: ``ℓ > 0.05`` with G = 1 (m); also the Phase-3 one-time lift-bonus height."""
GRASP_SUCCESS_STEPS = 10
"""Grasp success: consecutive control steps ``ℓ > 0.05 ∧ G`` must hold."""

W_LIFT_PLACE = 350.0
"""Pick-and-Place w_ℓ of the tapered lift (per m)."""
D_TAPER_M = 0.15
"""Pick-and-Place D_taper: the lift reward tapers by ``min(1, D/D_taper)`` near the destination (m)."""
LIFT_BONUS = 100.0
"""Pick-and-Place one-time lift bonus, fired once per episode when ``G ∧ ℓ > 0.05``."""
L_MIN_M = 0.02
"""Pick-and-Place L_min: lift below which the transport-related terms are off (m)."""
W_T = 100.0
"""Pick-and-Place w_T: weight of the transport potential ``D_{t−1} − D_t`` (per m)."""
PROXIMITY_BANDS: tuple[tuple[float, float], ...] = ((0.07, 30.0), (0.10, 30.0), (0.15, 15.0))
"""Pick-and-Place stepped proximity: ``(D upper bound m, reward)``, tightest band first;
only the tightest band that ``D`` falls in pays: +30 below 0.07, +30 below 0.10, +15 below 0.15."""
W_J1 = 50.0
"""Pick-and-Place w_j1: weight of the base-alignment term ``(1 − |Δq_1|/π)²``."""
W_J4 = 15.0
"""Pick-and-Place w_j4: weight of the wrist-tilt penalty ``max(0, q_4 − q_4*)`` (per rad)."""
Q4_STAR_RAD = 0.785
"""Pick-and-Place q_4*: wrist angle above which the tilt penalty acts (rad)."""
OVERHEIGHT_WEIGHT = 500.0
"""Pick-and-Place overheight penalty weight ``-500·(ℓ − 0.12)`` (per m)."""
OVERHEIGHT_M = 0.12
"""Pick-and-Place: lift above which the overheight penalty acts (m)."""
W_H = 120.0
"""Pick-and-Place w_h: weight of the hold-distance cost ``(D/D_max)·min(1, ℓ/0.10)``."""
D_MAX_PLACE_M = 0.5
"""Pick-and-Place D_max: the distance that scales the hold-distance cost (m)."""
HOLD_LIFT_SCALE_M = 0.10
"""Pick-and-Place: lift at which the hold-distance cost reaches full weight, ``min(1, ℓ/0.10)`` (m)."""
W_R = 30.0
"""Pick-and-Place w_r: weight of the release shaping ``(1 − D/δ_r)·(θ_g/(π/2))``."""
DELTA_R_M = 0.10
"""Pick-and-Place δ_r: destination radius inside which the release shaping acts (m)."""
RELEASE_LIFT_MAX_M = L_MIN_M
"""Pick-and-Place release shaping's lift gate ``ℓ < …`` (m). Not in the paper: Table 3's
cell is cut off after ``ℓ <``. We use L_min, the complement of the transport gate: the
gripper is rewarded for opening once the cube is held low over the destination."""
FLING_WEIGHT = 200.0
"""Pick-and-Place fling penalty weight ``-200·max(0, z_cube − (z_0 + 0.05))`` (per m)."""
FLING_HEIGHT_M = 0.05
"""Pick-and-Place: height above the cube's spawn Z z_0 at which an ungrasped cube is penalised (m)."""
PLACEMENT_BONUS = 1500.0
"""Pick-and-Place placement bonus, per step while ``D < 0.05 ∧ G = 0 ∧ v_cube < 0.3 m/s``."""
PLACE_RADIUS_M = 0.05
"""Pick-and-Place: cube-to-destination distance of the placement bonus and of success (m)."""
PLACE_SPEED_GATE_M_S = 0.3
"""Pick-and-Place placement-bonus velocity gate ``v_cube < 0.3 m/s``."""
PLACE_STILL_SPEED_M_S = 0.05
"""Pick-and-Place success: "nearly stationary" cube speed (m/s). Not in the paper, which
gives no number; we use a sixth of the placement gate, so a bouncing cube does not count."""
PLACE_SUCCESS_STEPS = 5
"""Pick-and-Place success: consecutive control steps the placed condition must hold."""

REACH_EPISODE_STEPS = 200
"""Reach and Reach-Hold episode length (paper: 200)."""
GRASP_EPISODE_STEPS = 300
"""Grasp episode length. Not in the paper; we use Pick-and-Place's 300, since Grasp is its
first half and success only ends Pick-and-Place (see :data:`PHASE_TABLE`)."""
PICK_PLACE_EPISODE_STEPS = 300
"""Pick-and-Place maximum episode length (paper: 300)."""


# ---------------------------------------------------------------------------
# Inputs and outputs
# ---------------------------------------------------------------------------

_NAN = float("nan")


@dataclass(frozen=True, slots=True)
class RewardInputs:
    """What one control step measured, as the reward functions read it.

    Fields a phase does not use may stay at their NaN default; a reward function
    raises ``ValueError`` naming any field it needs that is NaN. Every position is
    in the world frame with the arm's base at the origin.
    """

    action: np.ndarray
    """a, shape (5,), in [−1, 1]: the action applied this step."""
    prev_action: np.ndarray
    """a_prev, shape (5,): the previous step's action (zeros on the first step)."""
    gripper_angle_rad: float = _NAN
    """θ_g: gripper joint angle, 0 closed, π/2 fully open (rad)."""
    grasp_to_target_m: float = _NAN
    """Reach d = ‖x_grasp − x_tgt‖: grasp point to the target sphere's centre (m)."""
    ee_displacement_m: float = _NAN
    """Reach-Hold ‖Δx_EE‖: how far the end effector moved during this control step (m)."""
    grasp_to_cube_m: float = _NAN
    """d_cube = ‖x_grasp − x_cube‖: grasp point to the cube's centre (m)."""
    grasp_to_spawn_m: float = _NAN
    """‖x_grasp − x_spawn‖: grasp point to where the cube spawned this episode (m)."""
    contacts_left: int = 0
    """c_L: contact points between the left finger pad and the cube."""
    contacts_right: int = 0
    """c_R: contact points between the right finger pad and the cube."""
    cube_lift_m: float = _NAN
    """ℓ = z_cube − z_cube⁽⁰⁾: cube height above its spawn height (m; negative below it)."""
    cube_speed_m_s: float = _NAN
    """v_cube = ‖ẋ_cube‖: the cube's linear speed (m/s)."""
    cube_to_dest_m: float = _NAN
    """D = ‖x_cube − x_dest‖: cube centre to the destination point, the cube centre's
    position resting at the middle of the destination table (m)."""
    prev_cube_to_dest_m: float = _NAN
    """D_{t−1}: D at the previous step. :class:`PhaseTracker` fills it in."""
    dest_x_m: float = _NAN
    """x_dest, world X of the destination (m), for q_1* = π/2 − atan2(x_dest, y_dest)."""
    dest_y_m: float = _NAN
    """y_dest, world Y of the destination (m)."""
    q1_rad: float = _NAN
    """q_1: base joint angle (rad)."""
    q4_rad: float = _NAN
    """q_4: wrist joint angle (rad)."""
    lift_bonus_earned: bool = False
    """The Phase-3 one-time lift bonus was already paid this episode. :class:`PhaseTracker` fills it in."""


@dataclass(frozen=True, slots=True)
class StepReward:
    """One step's reward, its terms, and the per-step success and termination flags."""

    reward: float
    """The sum of ``terms``."""
    terms: dict[str, float]
    """Every term of the phase's formula by name; gated terms that are off read 0.0."""
    success_step: bool
    """This step meets the phase's per-step success condition (before the consecutive count)."""
    terminate: bool
    """This step's state ends the episode on its own (Grasp: the cube dropped)."""


def _require(inputs: RewardInputs, names: tuple[str, ...], phase: str) -> None:
    missing = [n for n in names if math.isnan(getattr(inputs, n))]
    if missing:
        raise ValueError(
            f"{phase} reward needs {', '.join(missing)} in RewardInputs; they are NaN "
            "(the env did not measure them)"
        )


# ---------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------


def action_penalty(action: np.ndarray, prev_action: np.ndarray) -> tuple[float, float]:
    """R_action split in its two parts: ``(-0.005‖a‖², -0.05‖a − a_prev‖²)``.

    Paper, Reward Functions: every phase adds R_action = −0.005‖a‖² − 0.05‖a − a_prev‖².
    """
    # plain floats: for five values this is cheaper than NumPy's per-call overhead
    sq = dsq = 0.0
    for u, v in zip(np.asarray(action).tolist(), np.asarray(prev_action).tolist(), strict=True):
        sq += u * u
        dsq += (u - v) * (u - v)
    return -ACTION_MAGNITUDE_WEIGHT * sq, -ACTION_SMOOTHNESS_WEIGHT * dsq


def valid_grasp(contacts_left: int, contacts_right: int, gripper_angle_rad: float) -> bool:
    """G = 1[c_L > 0 ∧ c_R > 0 ∧ θ_g < θ_close]: both fingers touch the cube and the
    gripper is at least partly closed (θ_close = 1.0 rad)."""
    return contacts_left > 0 and contacts_right > 0 and gripper_angle_rad < THETA_CLOSE_RAD


def grip_shaping(grasp_to_cube_m: float, gripper_angle_rad: float) -> float:
    """w_g·(1 − d_cube/ρ)₊·(1 − θ_g/(π/2))₊: closing the gripper pays only near the cube."""
    near = max(0.0, 1.0 - grasp_to_cube_m / RHO_M)
    closed = max(0.0, 1.0 - gripper_angle_rad / HALF_PI)
    return W_G * near * closed


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def base_angle_to_destination(dest_x_m: float, dest_y_m: float) -> float:
    """q_1* = π/2 − atan2(x_dest, y_dest): the base angle that points the arm at the destination
    (Table 3 note; with q_1 = 0 pointing along +X this is the destination's azimuth)."""
    return HALF_PI - math.atan2(dest_x_m, dest_y_m)


# ---------------------------------------------------------------------------
# Phase 1A and 1B: Reach, Reach-Hold
# ---------------------------------------------------------------------------


def _reach_terms(inputs: RewardInputs) -> dict[str, float]:
    d = inputs.grasp_to_target_m
    magnitude, smoothness = action_penalty(inputs.action, inputs.prev_action)
    return {
        "distance": -d / D_MAX_M,
        "proximity_bonus": max(0.0, 1.0 - d / DELTA_BONUS_M),
        "success_bonus": REACH_SUCCESS_BONUS if d < DELTA_SUCC_M else 0.0,
        "action_magnitude": magnitude,
        "action_smoothness": smoothness,
    }


def reach_reward(inputs: RewardInputs, check: bool = True) -> StepReward:
    """Phase 1A: R_1A = −d/d_max + max(0, 1 − d/δ_bonus) + 5·1[d < δ_succ] + R_action.

    Terms: ``distance, proximity_bonus, success_bonus, action_magnitude,
    action_smoothness``. Success whenever d < δ_succ; no early termination.
    ``check=False`` skips the NaN check of the inputs (the tracker checks an episode's first step).
    """
    if check:
        _require(inputs, ("grasp_to_target_m",), "reach")
    terms = _reach_terms(inputs)
    return StepReward(
        sum(terms.values()), terms, inputs.grasp_to_target_m < DELTA_SUCC_M, False
    )


def reach_hold_reward(inputs: RewardInputs, check: bool = True, scale: float = 1.0) -> StepReward:
    """Phase 1B: R_1B = R_1A − w_v‖Δx_EE‖ with w_v = 5 (R_1A with its R_action).

    ``scale`` multiplies ‖Δx_EE‖ (:data:`HOLD_PENALTY_SCALE`: 1 reads it per control step,
    24 as a speed in m/s). Terms: those of :func:`reach_reward` plus ``ee_movement``.
    Success as in Reach.
    """
    if check:
        _require(inputs, ("grasp_to_target_m", "ee_displacement_m"), "reach_hold")
    terms = _reach_terms(inputs)
    terms["ee_movement"] = -W_V * scale * inputs.ee_displacement_m
    return StepReward(
        sum(terms.values()), terms, inputs.grasp_to_target_m < DELTA_SUCC_M, False
    )


# ---------------------------------------------------------------------------
# Phase 2: Grasp
# ---------------------------------------------------------------------------

GRASP_TERMS = (
    "time", "approach", "grip_shaping", "grasp", "lift",
    "action_magnitude", "action_smoothness", "drop_spawn_distance",
)
"""Term names of :func:`grasp_reward`, in the formula's order."""


def grasp_reward(inputs: RewardInputs, check: bool = True) -> StepReward:
    """Phase 2: R_2 = −c_t − w_d·d_cube + w_g(1 − d_cube/ρ)₊(1 − θ_g/(π/2))₊ + r_g·G
    + w_ℓ·clip(ℓ, 0, 0.10)·G·1[ℓ > 0.005] + R_action.

    If the cube is more than 2 cm below its spawn Z (ℓ < −0.02) the reward switches to
    −c_t − w_d‖x_grasp − x_spawn‖ and the episode terminates; then ``time`` and
    ``drop_spawn_distance`` are the only non-zero terms.
    Per-step success: ℓ > 0.05 with G = 1 (:class:`PhaseTracker` counts 10 in a row).
    """
    if check:
        _require(
            inputs, ("gripper_angle_rad", "grasp_to_cube_m", "cube_lift_m", "grasp_to_spawn_m"),
            "grasp",
        )
    lift = inputs.cube_lift_m
    terms = dict.fromkeys(GRASP_TERMS, 0.0)
    terms["time"] = -C_T
    if lift < -DROP_M:
        terms["drop_spawn_distance"] = -W_D * inputs.grasp_to_spawn_m
        return StepReward(terms["time"] + terms["drop_spawn_distance"], terms, False, True)
    g = valid_grasp(inputs.contacts_left, inputs.contacts_right, inputs.gripper_angle_rad)
    terms["approach"] = -W_D * inputs.grasp_to_cube_m
    terms["grip_shaping"] = grip_shaping(inputs.grasp_to_cube_m, inputs.gripper_angle_rad)
    terms["grasp"] = R_G if g else 0.0
    if g and lift > LIFT_GATE_M:
        terms["lift"] = W_LIFT_GRASP * min(lift, LIFT_CLIP_M)
    terms["action_magnitude"], terms["action_smoothness"] = action_penalty(
        inputs.action, inputs.prev_action
    )
    return StepReward(sum(terms.values()), terms, g and lift > GRASP_SUCCESS_LIFT_M, False)


# ---------------------------------------------------------------------------
# Phase 3: Pick-and-Place (Table 3)
# ---------------------------------------------------------------------------

PICK_PLACE_TERMS = (
    "time", "approach", "grip_shaping", "grasp", "lift", "lift_bonus", "transport",
    "proximity", "j1_alignment", "j4_tilt", "overheight", "hold_distance", "release",
    "fling", "placement", "action_magnitude", "action_smoothness",
)
"""Term names of :func:`pick_place_reward`, in Table 3's order."""


def stepped_proximity(cube_to_dest_m: float) -> float:
    """Table 3 stepped proximity: +30 if D < 0.07, else +30 if D < 0.10, else +15 if D < 0.15."""
    for bound, value in PROXIMITY_BANDS:
        if cube_to_dest_m < bound:
            return value
    return 0.0


def pick_place_reward(
    inputs: RewardInputs,
    check: bool = True,
    prev_cube_to_dest_m: float | None = None,
    lift_bonus_earned: bool | None = None,
) -> StepReward:
    """Phase 3: the sum of Table 3's terms, each under its own gate.

    Always: time −c_t, approach −w_d·d_cube, grip shaping, grasp r_g·G, R_action.
    G ∧ ℓ > 0.005: tapered lift w_ℓ·clip(ℓ, 0, 0.10)·min(1, D/D_taper); hold-distance
    cost −w_h·(D/D_max)·min(1, ℓ/0.10).
    G ∧ ℓ > 0.05 ∧ not yet earned: one-time lift bonus +100.
    G ∧ ℓ > L_min: transport w_T·(D_{t−1} − D_t); stepped proximity; J1 alignment
    w_j1(1 − |Δq_1|/π)²; J4 tilt −w_j4·max(0, q_4 − q_4*).
    G ∧ ℓ > 0.12: overheight −500·(ℓ − 0.12).
    G ∧ D < δ_r ∧ ℓ < L_min: release shaping w_r(1 − D/δ_r)(θ_g/(π/2)).
    G = 0: fling −200·max(0, ℓ − 0.05) (z_cube − (z_0 + 0.05) = ℓ − 0.05);
    placement +1500 when also D < 0.05 and v_cube < 0.3 m/s.

    Per-step success: D < 0.05, G = 0 and v_cube < 0.05 m/s (5 in a row ends the episode).

    ``prev_cube_to_dest_m`` / ``lift_bonus_earned``, when given, stand in for the fields of
    the same name (:class:`PhaseTracker` passes its memory this way, without copying the
    inputs); ``check=False`` skips the NaN check.
    """
    if prev_cube_to_dest_m is None:
        prev_cube_to_dest_m = inputs.prev_cube_to_dest_m
    if lift_bonus_earned is None:
        lift_bonus_earned = inputs.lift_bonus_earned
    if check:
        _require(
            inputs,
            ("gripper_angle_rad", "grasp_to_cube_m", "cube_lift_m", "cube_speed_m_s",
             "cube_to_dest_m", "dest_x_m", "dest_y_m", "q1_rad", "q4_rad"),
            "pick_place",
        )
        if math.isnan(prev_cube_to_dest_m):
            raise ValueError("pick_place reward needs prev_cube_to_dest_m (D at the previous step)")
    lift = inputs.cube_lift_m
    dist = inputs.cube_to_dest_m
    theta = inputs.gripper_angle_rad
    g = valid_grasp(inputs.contacts_left, inputs.contacts_right, theta)
    terms = dict.fromkeys(PICK_PLACE_TERMS, 0.0)
    terms["time"] = -C_T
    terms["approach"] = -W_D * inputs.grasp_to_cube_m
    terms["grip_shaping"] = grip_shaping(inputs.grasp_to_cube_m, theta)
    terms["grasp"] = R_G if g else 0.0
    if g:
        if lift > LIFT_GATE_M:
            terms["lift"] = W_LIFT_PLACE * min(lift, LIFT_CLIP_M) * min(1.0, dist / D_TAPER_M)
            terms["hold_distance"] = (
                -W_H * (dist / D_MAX_PLACE_M) * min(1.0, lift / HOLD_LIFT_SCALE_M)
            )
        if lift > GRASP_SUCCESS_LIFT_M and not lift_bonus_earned:
            terms["lift_bonus"] = LIFT_BONUS
        if lift > L_MIN_M:
            terms["transport"] = W_T * (prev_cube_to_dest_m - dist)
            terms["proximity"] = stepped_proximity(dist)
            q1_star = base_angle_to_destination(inputs.dest_x_m, inputs.dest_y_m)
            dq1 = wrap_angle(inputs.q1_rad - q1_star)
            terms["j1_alignment"] = W_J1 * (1.0 - abs(dq1) / math.pi) ** 2
            terms["j4_tilt"] = -W_J4 * max(0.0, inputs.q4_rad - Q4_STAR_RAD)
        if lift > OVERHEIGHT_M:
            terms["overheight"] = -OVERHEIGHT_WEIGHT * (lift - OVERHEIGHT_M)
        if dist < DELTA_R_M and lift < RELEASE_LIFT_MAX_M:
            terms["release"] = W_R * (1.0 - dist / DELTA_R_M) * (theta / HALF_PI)
    else:
        terms["fling"] = -FLING_WEIGHT * max(0.0, lift - FLING_HEIGHT_M)
        if dist < PLACE_RADIUS_M and inputs.cube_speed_m_s < PLACE_SPEED_GATE_M_S:
            terms["placement"] = PLACEMENT_BONUS
    terms["action_magnitude"], terms["action_smoothness"] = action_penalty(
        inputs.action, inputs.prev_action
    )
    placed = (not g) and dist < PLACE_RADIUS_M and inputs.cube_speed_m_s < PLACE_STILL_SPEED_M_S
    return StepReward(sum(terms.values()), terms, placed, False)


# ---------------------------------------------------------------------------
# Phase table and the per-episode tracker
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PhaseSpec:
    """One curriculum phase as the env builds it."""

    phase: str
    """Phase id (``settings.PHASES``)."""
    title: str
    """The paper's name, e.g. ``Reach (1A)``."""
    reward_fn: Callable[..., StepReward]
    """The phase's reward function, ``reward_fn(inputs, check=True) -> StepReward``."""
    max_episode_steps: int
    """Episode length in control steps (truncation)."""
    success_steps: int
    """Consecutive control steps the per-step success condition must hold."""
    terminate_on_success: bool
    """Whether reaching success ends the episode."""
    success_rule: str
    """The success criterion in words (docs, ``info``)."""
    needs_cube: bool = field(default=True)
    """Whether the phase has a cube (Reach phases have the target sphere instead)."""


PHASE_TABLE: dict[str, PhaseSpec] = {
    "reach": PhaseSpec(
        "reach", "Reach (1A)", reach_reward, REACH_EPISODE_STEPS, 1, False,
        "d < 0.05 m (grasp point to target), at any step; no early termination", False,
    ),
    "reach_hold": PhaseSpec(
        "reach_hold", "Reach-Hold (1B)", reach_hold_reward, REACH_EPISODE_STEPS, 1, False,
        "d < 0.05 m (grasp point to target), at any step; no early termination", False,
    ),
    "grasp": PhaseSpec(
        "grasp", "Grasp (2)", grasp_reward, GRASP_EPISODE_STEPS, GRASP_SUCCESS_STEPS, False,
        "cube lift > 0.05 m with a valid grasp G for 10 consecutive steps; "
        "a drop (> 0.02 m below spawn) ends the episode",
    ),
    "pick_place": PhaseSpec(
        "pick_place", "Pick-and-Place (3)", pick_place_reward, PICK_PLACE_EPISODE_STEPS,
        PLACE_SUCCESS_STEPS, True,
        "cube within 0.05 m of the destination, ungrasped (G = 0), speed < 0.05 m/s "
        "for 5 consecutive steps; success ends the episode",
    ),
}
"""Phase id → :class:`PhaseSpec`. The env's episode length, reward and success come from here."""


def phase_spec(phase: str) -> PhaseSpec:
    """The :class:`PhaseSpec` of ``phase``; a clear error names the valid phase ids."""
    try:
        return PHASE_TABLE[phase]
    except KeyError:
        raise ValueError(
            f"unknown phase {phase!r}; valid phases: {', '.join(PHASE_TABLE)}"
        ) from None


@dataclass(frozen=True, slots=True)
class TrackedStep:
    """What :meth:`PhaseTracker.step` returns to the env."""

    reward: float
    terms: dict[str, float]
    """The reward function's terms (see :class:`StepReward`)."""
    success: bool
    """The phase's success criterion holds now (consecutive count reached)."""
    terminated: bool
    """The episode ends: a drop, or success where the phase ends on it."""
    success_streak: int
    """Consecutive steps the per-step success condition has held, this one included."""


class PhaseTracker:
    """Per-episode memory of a phase: consecutive-step success counter, the Phase-3
    one-time lift bonus, and D_{t−1} for the transport potential.

    Usage: ``tracker = PhaseTracker("grasp")``; at reset ``tracker.reset(cube_to_dest_m=D0)``
    (D0 only matters for Pick-and-Place); after each step ``tracker.step(inputs)``.
    ``ever_succeeded`` latches the first success of the episode.
    """

    def __init__(self, phase: str, hold_penalty: str = "displacement") -> None:
        self.spec = phase_spec(phase)
        self._pick_place = phase == "pick_place"
        try:
            self._hold_scale = HOLD_PENALTY_SCALE[hold_penalty]
        except KeyError:
            raise ValueError(
                f"unknown hold_penalty {hold_penalty!r}; valid: {', '.join(HOLD_PENALTY_SCALE)}"
            ) from None
        self._reach_hold = phase == "reach_hold"
        self.reset()

    def reset(self, cube_to_dest_m: float = _NAN) -> None:
        """Start a new episode; ``cube_to_dest_m`` is D at reset (the first D_{t−1})."""
        self._check = True  # the first step's inputs are checked for unmeasured fields
        self.streak = 0
        self.ever_succeeded = False
        self.lift_bonus_earned = False
        self.prev_cube_to_dest_m = cube_to_dest_m

    def step(self, inputs: RewardInputs) -> TrackedStep:
        """Score one step: supplies D_{t−1} and the lift-bonus flag, counts the streak."""
        check = self._check
        self._check = False
        if self._pick_place:
            prev = self.prev_cube_to_dest_m
            if math.isnan(prev):
                prev = inputs.cube_to_dest_m
            out = pick_place_reward(inputs, check, prev, self.lift_bonus_earned)
            self.prev_cube_to_dest_m = inputs.cube_to_dest_m
            if out.terms["lift_bonus"] > 0.0:
                self.lift_bonus_earned = True
        elif self._reach_hold:
            out = reach_hold_reward(inputs, check, self._hold_scale)
        else:
            out = self.spec.reward_fn(inputs, check)
        self.streak = self.streak + 1 if out.success_step else 0
        success = self.streak >= self.spec.success_steps
        self.ever_succeeded = self.ever_succeeded or success
        terminated = out.terminate or (success and self.spec.terminate_on_success)
        return TrackedStep(out.reward, out.terms, success, terminated, self.streak)

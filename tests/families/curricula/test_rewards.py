"""Reward terms, gates and success trackers of the four phases, on constructed states.

Expected values are worked by hand from the paper's formulas (Reward Functions, Table 3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tactile_rl.families.curricula import rewards as R
from tactile_rl.families.curricula.rewards import PhaseTracker, RewardInputs

ZERO = np.zeros(5)


def reach_state(d: float, action: np.ndarray = ZERO, prev: np.ndarray = ZERO,
                moved: float = 0.0) -> RewardInputs:
    return RewardInputs(action, prev, grasp_to_target_m=d, ee_displacement_m=moved)


def cube_state(**kw: float) -> RewardInputs:
    """A Grasp / Pick-and-Place state: gripper far from the cube, open, cube resting."""
    base: dict[str, float] = dict(
        gripper_angle_rad=math.pi / 2, grasp_to_cube_m=0.20, grasp_to_spawn_m=0.20,
        contacts_left=0, contacts_right=0, cube_lift_m=0.0, cube_speed_m_s=0.0,
        cube_to_dest_m=0.30, prev_cube_to_dest_m=0.30, dest_x_m=0.0, dest_y_m=0.20,
        q1_rad=0.0, q4_rad=0.0,
    )
    base.update(kw)
    return RewardInputs(ZERO, ZERO, **base)  # type: ignore[arg-type]


def held(**kw: float) -> RewardInputs:
    """A valid grasp (both fingers touch, gripper at 0.5 rad), lifted by ``cube_lift_m``."""
    base: dict[str, float] = dict(
        gripper_angle_rad=0.5, grasp_to_cube_m=0.0, contacts_left=2, contacts_right=3
    )
    base.update(kw)
    return cube_state(**base)


# --- R_action ----------------------------------------------------------------


def test_action_penalty_hand_values() -> None:
    a = np.array([1.0, -1.0, 0.5, 0.0, 0.0])
    prev = np.array([0.0, 0.0, 0.5, 1.0, 0.0])
    magnitude, smoothness = R.action_penalty(a, prev)
    # ‖a‖² = 1 + 1 + 0.25 = 2.25; ‖a − a_prev‖² = 1 + 1 + 0 + 1 = 3
    assert magnitude == pytest.approx(-0.005 * 2.25)
    assert smoothness == pytest.approx(-0.05 * 3.0)


# --- Reach 1A / Reach-Hold 1B --------------------------------------------------


def test_reach_far_only_distance_penalty() -> None:
    out = R.reach_reward(reach_state(0.25))
    assert out.terms["distance"] == pytest.approx(-0.5)
    assert out.terms["proximity_bonus"] == 0.0
    assert out.terms["success_bonus"] == 0.0
    assert out.reward == pytest.approx(-0.5)
    assert not out.success_step and not out.terminate


def test_reach_proximity_bonus_inside_10cm() -> None:
    out = R.reach_reward(reach_state(0.08))
    assert out.terms["proximity_bonus"] == pytest.approx(0.2)  # 1 − 0.08/0.10
    assert out.terms["success_bonus"] == 0.0
    assert out.reward == pytest.approx(-0.16 + 0.2)
    assert not out.success_step


def test_reach_success_inside_5cm_without_termination() -> None:
    out = R.reach_reward(reach_state(0.02))
    # −0.02/0.5 + (1 − 0.2) + 5
    assert out.reward == pytest.approx(-0.04 + 0.8 + 5.0)
    assert out.success_step and not out.terminate
    # the gate is strict: exactly δ_succ is not success
    assert not R.reach_reward(reach_state(0.05)).success_step


def test_reach_includes_action_penalty() -> None:
    a = np.full(5, 0.2)
    out = R.reach_reward(reach_state(0.25, action=a))
    assert out.terms["action_magnitude"] == pytest.approx(-0.005 * 0.2)
    assert out.terms["action_smoothness"] == pytest.approx(-0.05 * 0.2)
    assert out.reward == pytest.approx(-0.5 - 0.001 - 0.01)


def test_reach_hold_movement_penalty() -> None:
    still = R.reach_hold_reward(reach_state(0.02, moved=0.0))
    moving = R.reach_hold_reward(reach_state(0.02, moved=0.01))
    assert still.terms["ee_movement"] == 0.0
    assert moving.terms["ee_movement"] == pytest.approx(-0.05)  # −5 · 0.01
    assert moving.reward == pytest.approx(still.reward - 0.05)
    assert still.reward == pytest.approx(R.reach_reward(reach_state(0.02)).reward)


def test_reach_hold_penalty_read_as_a_speed_is_24_times_stronger() -> None:
    moved = reach_state(0.02, moved=0.01)
    per_step = PhaseTracker("reach_hold").step(moved).terms["ee_movement"]
    per_second = PhaseTracker("reach_hold", "velocity").step(moved).terms["ee_movement"]
    assert per_step == pytest.approx(-0.05)
    assert per_second == pytest.approx(-0.05 * 24)  # 0.01 m in 1/24 s is 0.24 m/s
    with pytest.raises(ValueError, match="unknown hold_penalty 'speed'; valid: displacement, velocity"):
        PhaseTracker("reach_hold", "speed")


def test_missing_input_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="ee_displacement_m"):
        R.reach_hold_reward(RewardInputs(ZERO, ZERO, grasp_to_target_m=0.1))
    with pytest.raises(ValueError, match="grasp_to_cube_m"):
        R.grasp_reward(RewardInputs(ZERO, ZERO, gripper_angle_rad=0.1, cube_lift_m=0.0,
                                    grasp_to_spawn_m=0.1))


# --- Grasp 2 ------------------------------------------------------------------


def test_valid_grasp_indicator() -> None:
    assert R.valid_grasp(1, 1, 0.99)
    assert not R.valid_grasp(0, 1, 0.5)
    assert not R.valid_grasp(1, 0, 0.5)
    assert not R.valid_grasp(2, 2, 1.0)  # wide-open fingers around the cube do not count


def test_grasp_far_open() -> None:
    out = R.grasp_reward(cube_state())
    assert out.terms["time"] == pytest.approx(-0.3)
    assert out.terms["approach"] == pytest.approx(-0.4)  # −2 · 0.20
    assert out.terms["grip_shaping"] == 0.0
    assert out.reward == pytest.approx(-0.7)
    assert not out.success_step and not out.terminate


def test_grasp_grip_shaping_gated_by_proximity() -> None:
    # 2 cm from the cube, gripper half closed (π/4): (1 − 0.4)·(1 − 0.5) = 0.3
    near = R.grasp_reward(cube_state(grasp_to_cube_m=0.02, gripper_angle_rad=math.pi / 4))
    assert near.terms["grip_shaping"] == pytest.approx(0.3)
    far = R.grasp_reward(cube_state(grasp_to_cube_m=0.06, gripper_angle_rad=0.0))
    assert far.terms["grip_shaping"] == 0.0


def test_grasp_reward_and_lift_gate() -> None:
    resting = R.grasp_reward(held(cube_lift_m=0.003))
    assert resting.terms["grasp"] == 5.0
    assert resting.terms["lift"] == 0.0  # ℓ ≤ 0.005: lift gate off
    lifted = R.grasp_reward(held(cube_lift_m=0.03))
    assert lifted.terms["lift"] == pytest.approx(15.0)  # 500 · 0.03
    high = R.grasp_reward(held(cube_lift_m=0.25))
    assert high.terms["lift"] == pytest.approx(50.0)  # clipped at 0.10
    # grip shaping at the cube (d_cube = 0), θ = 0.5: 1 − 0.5/(π/2)
    expected = -0.3 + 0.0 + (1 - 0.5 / (math.pi / 2)) + 5.0 + 15.0
    assert lifted.reward == pytest.approx(expected)


def test_grasp_lift_needs_valid_grasp() -> None:
    # touching with one finger only: no grasp reward and no lift reward even if lifted
    out = R.grasp_reward(held(cube_lift_m=0.06, contacts_right=0))
    assert out.terms["grasp"] == 0.0 and out.terms["lift"] == 0.0
    assert not out.success_step


def test_grasp_success_step_condition() -> None:
    assert R.grasp_reward(held(cube_lift_m=0.051)).success_step
    assert not R.grasp_reward(held(cube_lift_m=0.049)).success_step
    assert not R.grasp_reward(held(cube_lift_m=0.06, gripper_angle_rad=1.2)).success_step


def test_grasp_drop_switches_reward_and_terminates() -> None:
    out = R.grasp_reward(held(cube_lift_m=-0.021, grasp_to_spawn_m=0.15))
    assert out.terminate and not out.success_step
    assert out.reward == pytest.approx(-0.3 - 2.0 * 0.15)
    assert out.terms["drop_spawn_distance"] == pytest.approx(-0.3)
    assert out.terms["grasp"] == 0.0 and out.terms["approach"] == 0.0
    assert sum(out.terms.values()) == pytest.approx(out.reward)
    assert not R.grasp_reward(held(cube_lift_m=-0.019)).terminate


# --- Pick-and-Place 3 (Table 3) ---------------------------------------------------


def test_pick_place_always_terms_equal_grasp_base() -> None:
    out = R.pick_place_reward(cube_state())
    assert out.reward == pytest.approx(-0.7)
    assert set(out.terms) == set(R.PICK_PLACE_TERMS)
    assert not out.success_step


def test_pick_place_lift_taper_and_hold_cost() -> None:
    # ℓ = 0.01 (> 0.005, < L_min): lift and hold cost on, transport terms off
    out = R.pick_place_reward(held(cube_lift_m=0.01, cube_to_dest_m=0.075,
                                   prev_cube_to_dest_m=0.2))
    assert out.terms["lift"] == pytest.approx(350 * 0.01 * 0.5)  # min(1, 0.075/0.15)
    assert out.terms["hold_distance"] == pytest.approx(-120 * (0.075 / 0.5) * 0.1)
    assert out.terms["transport"] == 0.0 and out.terms["proximity"] == 0.0
    assert out.terms["j1_alignment"] == 0.0 and out.terms["lift_bonus"] == 0.0
    far = R.pick_place_reward(held(cube_lift_m=0.2, cube_to_dest_m=0.3))
    assert far.terms["lift"] == pytest.approx(350 * 0.10)  # clip and no taper
    off = R.pick_place_reward(held(cube_lift_m=0.004))
    assert off.terms["lift"] == 0.0 and off.terms["hold_distance"] == 0.0


def test_pick_place_transport_gate() -> None:
    on = R.pick_place_reward(held(cube_lift_m=0.03, cube_to_dest_m=0.18,
                                  prev_cube_to_dest_m=0.20))
    assert on.terms["transport"] == pytest.approx(100 * 0.02)
    ungrasped = R.pick_place_reward(cube_state(cube_lift_m=0.03, cube_to_dest_m=0.18,
                                               prev_cube_to_dest_m=0.20))
    assert ungrasped.terms["transport"] == 0.0
    low = R.pick_place_reward(held(cube_lift_m=0.015, cube_to_dest_m=0.18,
                                   prev_cube_to_dest_m=0.20))
    assert low.terms["transport"] == 0.0


@pytest.mark.parametrize(("dist", "expected"), [
    (0.20, 0.0), (0.149, 15.0), (0.12, 15.0), (0.099, 30.0), (0.08, 30.0), (0.06, 30.0),
])
def test_stepped_proximity_tightest_band_only(dist: float, expected: float) -> None:
    assert R.stepped_proximity(dist) == expected
    out = R.pick_place_reward(held(cube_lift_m=0.03, cube_to_dest_m=dist,
                                   prev_cube_to_dest_m=dist))
    assert out.terms["proximity"] == expected


def test_j1_alignment_and_base_angle() -> None:
    # destination on +Y: q_1* = π/2 − atan2(0, 0.2) = π/2
    assert R.base_angle_to_destination(0.0, 0.2) == pytest.approx(math.pi / 2)
    # destination on +X: q_1* = π/2 − π/2 = 0
    assert R.base_angle_to_destination(0.2, 0.0) == pytest.approx(0.0)
    aligned = R.pick_place_reward(held(cube_lift_m=0.03, q1_rad=math.pi / 2))
    assert aligned.terms["j1_alignment"] == pytest.approx(50.0)
    half = R.pick_place_reward(held(cube_lift_m=0.03, q1_rad=0.0))
    assert half.terms["j1_alignment"] == pytest.approx(50 * 0.25)  # (1 − (π/2)/π)²
    # error wraps: q_1 − q_1* = (−π + 0.1) − π/2 = −1.5π + 0.1 → +0.5π + 0.1
    wrapped = R.pick_place_reward(held(cube_lift_m=0.03, q1_rad=-math.pi + 0.1))
    err = math.pi / 2 + 0.1
    assert wrapped.terms["j1_alignment"] == pytest.approx(50 * (1 - err / math.pi) ** 2)


def test_j4_tilt_penalty() -> None:
    tilted = R.pick_place_reward(held(cube_lift_m=0.03, q4_rad=1.285))
    assert tilted.terms["j4_tilt"] == pytest.approx(-15 * 0.5)
    level = R.pick_place_reward(held(cube_lift_m=0.03, q4_rad=0.5))
    assert level.terms["j4_tilt"] == 0.0


def test_overheight_penalty() -> None:
    assert R.pick_place_reward(held(cube_lift_m=0.15)).terms["overheight"] == pytest.approx(
        -500 * 0.03
    )
    assert R.pick_place_reward(held(cube_lift_m=0.11)).terms["overheight"] == 0.0
    assert R.pick_place_reward(cube_state(cube_lift_m=0.15)).terms["overheight"] == 0.0


def test_release_shaping_gate() -> None:
    theta = 0.8  # still a valid grasp (< 1.0), partly open
    out = R.pick_place_reward(held(cube_lift_m=0.01, cube_to_dest_m=0.04,
                                   gripper_angle_rad=theta))
    assert out.terms["release"] == pytest.approx(30 * 0.6 * theta / (math.pi / 2))
    too_far = R.pick_place_reward(held(cube_lift_m=0.01, cube_to_dest_m=0.11))
    assert too_far.terms["release"] == 0.0
    too_high = R.pick_place_reward(held(cube_lift_m=0.03, cube_to_dest_m=0.04))
    assert too_high.terms["release"] == 0.0


def test_fling_penalty_only_ungrasped() -> None:
    flung = R.pick_place_reward(cube_state(cube_lift_m=0.09, cube_speed_m_s=1.0))
    assert flung.terms["fling"] == pytest.approx(-200 * 0.04)
    carried = R.pick_place_reward(held(cube_lift_m=0.09))
    assert carried.terms["fling"] == 0.0
    low = R.pick_place_reward(cube_state(cube_lift_m=0.04))
    assert low.terms["fling"] == 0.0


def test_placement_bonus_velocity_gate_and_success_step() -> None:
    placed = R.pick_place_reward(cube_state(cube_to_dest_m=0.03, cube_speed_m_s=0.01))
    assert placed.terms["placement"] == 1500.0
    assert placed.success_step
    sliding = R.pick_place_reward(cube_state(cube_to_dest_m=0.03, cube_speed_m_s=0.2))
    assert sliding.terms["placement"] == 1500.0  # under the 0.3 m/s gate …
    assert not sliding.success_step  # … but not nearly still
    fast = R.pick_place_reward(cube_state(cube_to_dest_m=0.03, cube_speed_m_s=0.31))
    assert fast.terms["placement"] == 0.0
    grasped = R.pick_place_reward(held(cube_to_dest_m=0.03))
    assert grasped.terms["placement"] == 0.0 and not grasped.success_step
    outside = R.pick_place_reward(cube_state(cube_to_dest_m=0.051))
    assert outside.terms["placement"] == 0.0 and not outside.success_step


def test_pick_place_full_sum_hand_computed() -> None:
    a = np.array([0.1, 0.0, 0.0, 0.0, 0.0])
    x = RewardInputs(
        a, ZERO, gripper_angle_rad=0.5, grasp_to_cube_m=0.01, contacts_left=1, contacts_right=1,
        cube_lift_m=0.06, cube_speed_m_s=0.1, cube_to_dest_m=0.12, prev_cube_to_dest_m=0.13,
        dest_x_m=0.0, dest_y_m=0.2, q1_rad=math.pi / 2, q4_rad=1.0, lift_bonus_earned=False,
    )
    out = R.pick_place_reward(x)
    expected = (
        -0.3 - 2 * 0.01
        + (1 - 0.01 / 0.05) * (1 - 0.5 / (math.pi / 2))
        + 5.0
        + 350 * 0.06 * (0.12 / 0.15)
        + 100.0
        + 100 * 0.01
        + 15.0
        + 50.0
        - 15 * (1.0 - 0.785)
        - 120 * (0.12 / 0.5) * 0.6
        - 0.005 * 0.01 - 0.05 * 0.01
    )
    assert out.reward == pytest.approx(expected)
    assert sum(out.terms.values()) == pytest.approx(out.reward)


# --- Trackers and the phase table ---------------------------------------------------


def test_phase_table_lengths_and_rules() -> None:
    assert R.PHASE_TABLE["reach"].max_episode_steps == 200
    assert R.PHASE_TABLE["reach_hold"].max_episode_steps == 200
    assert R.PHASE_TABLE["grasp"].max_episode_steps == 300
    assert R.PHASE_TABLE["pick_place"].max_episode_steps == 300
    assert R.PHASE_TABLE["grasp"].success_steps == 10
    assert R.PHASE_TABLE["pick_place"].success_steps == 5
    assert R.PHASE_TABLE["pick_place"].terminate_on_success
    assert not R.PHASE_TABLE["reach"].terminate_on_success
    from tactile_rl.families.curricula.settings import PHASES

    assert tuple(R.PHASE_TABLE) == PHASES


def test_unknown_phase_names_valid_choices() -> None:
    with pytest.raises(ValueError, match="reach, reach_hold, grasp, pick_place"):
        PhaseTracker("lift")


def test_reach_tracker_succeeds_each_step_inside() -> None:
    t = PhaseTracker("reach")
    assert not t.step(reach_state(0.06)).success
    step = t.step(reach_state(0.04))
    assert step.success and not step.terminated
    assert not t.step(reach_state(0.06)).success
    assert t.ever_succeeded


def test_grasp_tracker_needs_ten_consecutive_steps() -> None:
    t = PhaseTracker("grasp")
    up = held(cube_lift_m=0.06, grasp_to_spawn_m=0.06)
    for _ in range(9):
        assert not t.step(up).success
    # a one-step slip resets the counter
    assert not t.step(held(cube_lift_m=0.04, grasp_to_spawn_m=0.04)).success
    assert t.streak == 0
    results = [t.step(up) for _ in range(10)]
    assert [r.success for r in results] == [False] * 9 + [True]
    assert results[-1].success_streak == 10
    assert not results[-1].terminated  # Grasp does not end on success
    assert t.ever_succeeded


def test_grasp_tracker_terminates_on_drop() -> None:
    t = PhaseTracker("grasp")
    assert t.step(cube_state(cube_lift_m=-0.03)).terminated


def test_pick_place_tracker_lift_bonus_once_and_transport_potential() -> None:
    t = PhaseTracker("pick_place")
    t.reset(cube_to_dest_m=0.30)
    first = t.step(held(cube_lift_m=0.06, cube_to_dest_m=0.28))
    assert first.terms["lift_bonus"] == 100.0
    assert first.terms["transport"] == pytest.approx(100 * 0.02)  # D_{t−1} from reset
    second = t.step(held(cube_lift_m=0.06, cube_to_dest_m=0.25))
    assert second.terms["lift_bonus"] == 0.0
    assert second.terms["transport"] == pytest.approx(100 * 0.03)
    t.reset(cube_to_dest_m=0.30)
    assert t.step(held(cube_lift_m=0.06, cube_to_dest_m=0.30)).terms["lift_bonus"] == 100.0


def test_pick_place_tracker_success_after_five_still_steps_terminates() -> None:
    t = PhaseTracker("pick_place")
    t.reset(cube_to_dest_m=0.03)
    placed = cube_state(cube_to_dest_m=0.03, cube_speed_m_s=0.01)
    steps = [t.step(placed) for _ in range(5)]
    assert [s.success for s in steps] == [False] * 4 + [True]
    assert [s.terminated for s in steps] == [False] * 4 + [True]


def test_tracker_checks_the_first_step_of_each_episode() -> None:
    t = PhaseTracker("reach_hold")
    with pytest.raises(ValueError, match="ee_displacement_m"):
        t.step(RewardInputs(ZERO, ZERO, grasp_to_target_m=0.1))
    t.reset()
    assert t.step(reach_state(0.1, moved=0.0)).reward == pytest.approx(-0.2)


def test_pick_place_memory_arguments_override_fields() -> None:
    x = held(cube_lift_m=0.06, cube_to_dest_m=0.20, prev_cube_to_dest_m=0.20)
    out = R.pick_place_reward(x, prev_cube_to_dest_m=0.25, lift_bonus_earned=True)
    assert out.terms["transport"] == pytest.approx(100 * 0.05)
    assert out.terms["lift_bonus"] == 0.0

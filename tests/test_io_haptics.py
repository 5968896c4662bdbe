"""Paired PD controllers (eq. 9, Table 2), mode switching, limited control, command map."""

from __future__ import annotations

import numpy as np
import pytest

from ladjax.io.haptics import (
    LIMITED_KP_Y,
    TABLE2,
    ButtonToggle,
    CommandMap,
    PairedControllers,
    PDController,
)

U = np.array([0.01, 0.02, -0.005])
D = np.array([-0.02, 0.01, 0.004])


def test_standard_mode_centres_user_and_demonstrator_follows_user():
    pc = PairedControllers()
    out = pc(0.0, U, D, assist=False)
    np.testing.assert_array_equal(out.target_user, 0.0)
    np.testing.assert_array_equal(out.target_demonstrator, U)
    np.testing.assert_allclose(out.force_user, np.multiply(TABLE2.user_standard.kp, -U))
    np.testing.assert_allclose(
        out.force_demonstrator, np.multiply(TABLE2.demonstrator_standard.kp, U - D)
    )


def test_assistance_mode_centres_demonstrator_and_user_follows_demonstrator():
    pc = PairedControllers()
    out = pc(0.0, U, D, assist=True)
    np.testing.assert_array_equal(out.target_demonstrator, 0.0)
    np.testing.assert_array_equal(out.target_user, D)
    np.testing.assert_allclose(out.force_user, np.multiply(TABLE2.user_assistance.kp, D - U))
    np.testing.assert_allclose(
        out.force_demonstrator, np.multiply(TABLE2.demonstrator_assistance.kp, -D)
    )


def test_table2_values():
    assert TABLE2.user_standard.kp == (15, 5, 10)
    assert TABLE2.user_assistance.kp == (50, 50, 50)
    assert TABLE2.demonstrator_standard.kp == (30, 10, 20)
    assert TABLE2.demonstrator_assistance.kp == (15, 5, 10)
    assert all(g.kd == (0.1, 0.1, 0.1) for g in TABLE2)


def test_limited_control_raises_user_y_gain_only_for_right_turns_in_standard_mode():
    pc = PairedControllers(limited_control=True)
    right = np.array([0.01, -0.02, 0.0])
    left = np.array([0.01, 0.02, 0.0])
    out = pc(0.0, right, D, assist=False)
    assert out.kp_user.tolist() == [15.0, LIMITED_KP_Y, 10.0]
    assert out.force_user[1] == pytest.approx(LIMITED_KP_Y * 0.02)  # resists the right turn
    assert pc(0.01, left, D, assist=False).kp_user.tolist() == [15.0, 5.0, 10.0]
    # restored during assistance
    assert pc(0.02, right, D, assist=True).kp_user.tolist() == [50.0, 50.0, 50.0]
    # and off unless asked for
    assert PairedControllers()(0.0, right, D, False).kp_user.tolist() == [15.0, 5.0, 10.0]


def test_derivative_term_and_reset_on_mode_switch():
    pc = PairedControllers()
    pc(0.0, np.zeros(3), np.zeros(3), assist=False)
    u1 = np.array([0.0, 0.001, 0.0])
    out = pc(0.001, u1, np.zeros(3), assist=False)
    # e went 0 -> -0.001 in 1 ms: de/dt = -1 m/s, Kd 0.1 -> -0.1 N on top of Kp e
    assert out.force_user[1] == pytest.approx(5.0 * -0.001 + 0.1 * -1.0)
    # a mode switch moves the target: no derivative kick on the first step after it
    out = pc(0.002, u1, np.array([0.0, 0.03, 0.0]), assist=True)
    assert out.force_user[1] == pytest.approx(50.0 * (0.03 - 0.001))


def test_force_limit_keeps_direction():
    pd = PDController(max_force=9.0)
    f = pd(0.0, [1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [100.0] * 3, [0.0] * 3)
    assert np.linalg.norm(f) == pytest.approx(9.0)
    assert f[0] == pytest.approx(f[1])


def test_button_toggle_and_hold():
    t = ButtonToggle(debounce=0.05)
    seq = [(0.0, 0), (0.1, 1), (0.2, 1), (0.3, 0), (0.31, 1), (0.32, 0), (0.5, 1), (0.6, 0)]
    # the bounce at 0.31 s is ignored; presses at 0.1 s and 0.5 s toggle on then off
    assert [t(ti, b) for ti, b in seq] == [False, True, True, True, True, True, False, False]
    h = ButtonToggle(mode="hold", debounce=0.0)
    assert [h(ti, b) for ti, b in [(0, 0), (1, 1), (2, 1), (3, 0)]] == [False, True, True, False]
    with pytest.raises(ValueError, match="mode"):
        ButtonToggle(mode="latch")


def test_command_map_directions_deadband_and_impairment():
    m = CommandMap(travel=0.05, deadband=0.0, v_max=0.7, w_max=0.5)
    np.testing.assert_allclose(m([0.05, -0.05, 0.0]), [0.7, -0.5])
    np.testing.assert_allclose(m([0.1, 0.025, 0.0]), [0.7, 0.25])
    assert np.all(CommandMap(deadband=0.003)([0.002, -0.002, 0.0]) == 0.0)
    lim = CommandMap(deadband=0.0, right_turn_limit=0.15)
    np.testing.assert_allclose(lim([0.0, -0.05, 0.0]), [0.0, -0.15])
    np.testing.assert_allclose(lim([0.0, 0.05, 0.0]), [0.0, 0.5])  # left turns unaffected

"""Paired haptic PD controllers (paper §6.1, eq. 9, Table 2) and the grip-to-command map.

Each Falcon is driven by ``u = Kp e + Kd de/dt`` with ``e = b - c`` (desired minus current grip
position) and diagonal gains. Two modes, switched by the demonstrator's button (``h_t``):

* **standard** (S): the user's unit is centred (``b_U = 0``) and the demonstrator's unit
  follows the user's grip (``b_D = c_U``), so the demonstrator feels the user's commands;
* **assistance** (A): the demonstrator's unit is centred (``b_D = 0``) and the user's unit
  follows the demonstrator's (``b_U = c_D``), so the user feels the takeover.

Limited control (§6.1.2): in standard mode the user's ``Kp_y`` becomes 100 while the user's grip
``y`` is negative (a right turn), resisting right turns; in assistance the Table 2 value is
restored.

Units: positions in metres, forces in newtons, so ``Kp`` is N/m and ``Kd`` N s/m (the paper
does not state its units; with these, Table 2 gives about 1 N at 6 cm in standard mode).
The grip frame is ``x`` forward, ``y`` left (REP-103), so grip ``x`` maps to linear and grip
``y`` to angular velocity, ``y < 0`` a right turn.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ladjax.io._check import vector


class PDGains(NamedTuple):
    """Diagonal PD gains.

    Attributes:
        kp: ``(3,)`` position gains (x, y, z) [N/m].
        kd: ``(3,)`` derivative gains (x, y, z) [N s/m].
    """

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]


class Table2(NamedTuple):
    """The four parameter sets ``theta^S_U, theta^A_U, theta^S_D, theta^A_D``."""

    user_standard: PDGains = PDGains((15.0, 5.0, 10.0), (0.1, 0.1, 0.1))
    user_assistance: PDGains = PDGains((50.0, 50.0, 50.0), (0.1, 0.1, 0.1))
    demonstrator_standard: PDGains = PDGains((30.0, 10.0, 20.0), (0.1, 0.1, 0.1))
    demonstrator_assistance: PDGains = PDGains((15.0, 5.0, 10.0), (0.1, 0.1, 0.1))


TABLE2 = Table2()
LIMITED_KP_Y = 100.0
"""The user's y position gain [N/m] while limited control resists a right turn (§6.1.2)."""


class PairedOutput(NamedTuple):
    """One step of the paired controllers.

    Attributes:
        force_user: ``(3,)`` force for the user's unit [N].
        force_demonstrator: ``(3,)`` force for the demonstrator's unit [N].
        target_user: ``(3,)`` desired position ``b_U`` [m].
        target_demonstrator: ``(3,)`` desired position ``b_D`` [m].
        kp_user: ``(3,)`` the user's position gains in effect [N/m].
        kp_demonstrator: ``(3,)`` the demonstrator's position gains in effect [N/m].
        assist: the mode used (``True``: assistance).
    """

    force_user: np.ndarray
    force_demonstrator: np.ndarray
    target_user: np.ndarray
    target_demonstrator: np.ndarray
    kp_user: np.ndarray
    kp_demonstrator: np.ndarray
    assist: bool


@dataclass
class PDController:
    """One PD controller ``u = Kp e + Kd de/dt`` with a finite-difference derivative.

    The derivative is reset whenever the gains' set or the target's source changes (a mode
    switch), which avoids a derivative kick from the target's jump.
    """

    max_force: float = 9.0
    _e_prev: np.ndarray | None = field(default=None, repr=False)
    _t_prev: float | None = field(default=None, repr=False)

    def reset(self) -> None:
        self._e_prev, self._t_prev = None, None

    def __call__(self, t: float, target, current, kp, kd) -> np.ndarray:
        """Force [N] at time ``t`` [s] for ``target``/``current`` (3,) [m] and gains (3,)."""
        e = np.asarray(target, float) - np.asarray(current, float)
        de = np.zeros(3)
        if self._e_prev is not None and self._t_prev is not None and t > self._t_prev:
            de = (e - self._e_prev) / (t - self._t_prev)
        self._e_prev, self._t_prev = e, t
        u = np.asarray(kp, float) * e + np.asarray(kd, float) * de
        n = float(np.linalg.norm(u))
        if n > self.max_force:  # the device saturates too; keep the direction
            u = u * (self.max_force / n)
        return u


@dataclass
class PairedControllers:
    """The user's and demonstrator's PD controllers with mode switching (§6.1).

    Args:
        gains: the four Table 2 parameter sets.
        limited_control: apply the limited-control gain (§6.1.2).
        limited_kp_y: the user's ``Kp_y`` [N/m] while limited control resists.
        max_force: force limit per unit [N] (the Falcon gives about 9 N).
    """

    gains: Table2 = TABLE2
    limited_control: bool = False
    limited_kp_y: float = LIMITED_KP_Y
    max_force: float = 9.0
    _user: PDController = field(init=False, repr=False)
    _demo: PDController = field(init=False, repr=False)
    _mode: bool | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._user = PDController(self.max_force)
        self._demo = PDController(self.max_force)

    def user_gains(self, assist: bool, user_position) -> PDGains:
        """The user's gains in effect: Table 2, with ``Kp_y`` raised under limited control."""
        g = self.gains.user_assistance if assist else self.gains.user_standard
        if self.limited_control and not assist and float(user_position[1]) < 0.0:
            g = PDGains((g.kp[0], self.limited_kp_y, g.kp[2]), g.kd)
        return g

    def __call__(
        self, t: float, user_position, demonstrator_position, assist: bool
    ) -> PairedOutput:
        """Forces for both units at time ``t`` [s] given both grips (3,) [m] and the mode."""
        c_u = vector("user_position", user_position, 3, "[m]")
        c_d = vector("demonstrator_position", demonstrator_position, 3, "[m]")
        assist = bool(assist)
        if assist != self._mode:
            self._user.reset()
            self._demo.reset()
            self._mode = assist
        if assist:
            b_u, b_d = c_d, np.zeros(3)
            g_d = self.gains.demonstrator_assistance
        else:
            b_u, b_d = np.zeros(3), c_u
            g_d = self.gains.demonstrator_standard
        g_u = self.user_gains(assist, c_u)
        f_u = self._user(t, b_u, c_u, g_u.kp, g_u.kd)
        f_d = self._demo(t, b_d, c_d, g_d.kp, g_d.kd)
        return PairedOutput(
            f_u, f_d, b_u, b_d, np.asarray(g_u.kp, float), np.asarray(g_d.kp, float), assist
        )


class ButtonToggle:
    """Turn a grip button into the takeover signal ``h_t``.

    ``mode="toggle"`` (the paper): each press (rising edge) flips ``h``; ``mode="hold"``:
    ``h`` is true while the button is held. A press shorter than ``debounce`` seconds after
    the previous edge is ignored.
    """

    def __init__(self, mask: int = 0x1, mode: str = "toggle", debounce: float = 0.05) -> None:
        if mode not in ("toggle", "hold"):
            raise ValueError(f"mode: expected 'toggle' or 'hold', got {mode!r}")
        self.mask, self.mode, self.debounce = mask, mode, float(debounce)
        self.h = False
        self._pressed = False
        self._t_edge = -np.inf

    def __call__(self, t: float, buttons: int) -> bool:
        pressed = bool(buttons & self.mask)
        if pressed != self._pressed and t - self._t_edge >= self.debounce:
            self._pressed = pressed
            self._t_edge = t
            if self.mode == "hold":
                self.h = pressed
            elif pressed:
                self.h = not self.h
        return self.h


@dataclass(frozen=True)
class CommandMap:
    """Grip position -> command velocity ``(u_x [m/s], u_theta [rad/s])``.

    ``u_x = v_max * clip(x / travel)``, ``u_theta = w_max * clip(y / travel)`` after a dead
    band (grip ``y < 0`` gives ``u_theta < 0``, a right turn). ``right_turn_limit`` applies the
    impairment of the paper (right turns limited to that rate [rad/s]; ``None``: off).

    Attributes:
        travel: grip displacement [m] for full speed.
        deadband: grip displacement [m] read as zero.
        v_max: linear velocity at full travel [m/s].
        w_max: angular velocity at full travel [rad/s].
        right_turn_limit: the impairment's right-turn clamp [rad/s] or ``None``.
    """

    travel: float = 0.05
    deadband: float = 0.003
    v_max: float = 0.7
    w_max: float = 0.5
    right_turn_limit: float | None = None

    def __call__(self, position) -> np.ndarray:
        p = np.asarray(position, float)
        out = np.zeros(2)
        for i, vmax in ((0, self.v_max), (1, self.w_max)):
            q = p[i]
            q = 0.0 if abs(q) < self.deadband else q - np.sign(q) * self.deadband
            out[i] = vmax * np.clip(q / (self.travel - self.deadband), -1.0, 1.0)
        if self.right_turn_limit is not None:
            out[1] = max(out[1], -abs(self.right_turn_limit))
        return out

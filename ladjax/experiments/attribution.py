"""Where and when assistance happened along the course (paper Fig. 12).

Every assistance step is attributed to the turn zone it happened in; a step outside every
zone while the user is still turning left (a takeover just after a left turn) counts as a
left turn too. Onsets are measured per lap and hard-turn zone, in metres along the
centreline from the zone's start.
"""

from __future__ import annotations

import math

import numpy as np

from ladjax.experiments.summary_stats import stats

LEFT_TURN_RATE = 0.05
"""The user's angular command [rad/s] above which they are turning left (REP-103: left is
positive); the driver's command on a straight is zero and its left turns reach 0.5 rad/s."""


def zone_attribution(course, assist, zone, progress=None, user_turn=None) -> dict:
    """Where assistance steps happened: counts per zone kind, the fraction inside
    hard-right-turn zones and, given the arc length ``progress`` [m] of each step, how far
    outside the nearest hard-turn zone the others were.

    Args:
        course: the course (``zone_kinds``, ``zone_names``; for ``progress`` also
            ``zone_s``, ``zone_before``, ``zone_after``, ``hard`` and ``line.length``).
        assist: ``(..., T)`` bool, the assistance flag of every step.
        zone: ``(..., T)`` int, the zone index of every step (``-1``: outside every zone).
        progress: optional ``(..., T)`` arc length along the centreline [m].
        user_turn: optional ``(..., T)`` the user's angular command [rad/s]. A step outside
            every zone while it exceeds :data:`LEFT_TURN_RATE` counts as ``left`` (and in
            ``left_turning_user``), not ``none``.

    Returns:
        ``{"steps", "hard_right", "soft_right", "left", "none", "hard_fraction",
        "left_turning_user", "per_zone", "outside_hard_max_m"}``; ``left`` counts the steps
        on a left turn's arc and those of a user still turning left.
    """
    kinds = np.array([*course.zone_kinds, "none"])
    on = np.asarray(assist, bool)
    z = np.asarray(zone)[on]
    k = kinds[np.where(z < 0, len(kinds) - 1, z)]
    turning_left = np.zeros(k.shape, bool)
    if user_turn is not None:
        turning_left = (np.asarray(user_turn, float)[on] > LEFT_TURN_RATE) & (k == "none")
        k = np.where(turning_left, "left", k)
    counts = {kind: int(np.sum(k == kind)) for kind in ("hard_right", "soft_right", "left", "none")}
    total = int(z.size)
    per_zone = {name: int(np.sum(z == i)) for i, name in enumerate(course.zone_names)}
    out = {
        "steps": total,
        **counts,
        "hard_fraction": counts["hard_right"] / total if total else None,
        "left_turning_user": int(turning_left.sum()),
        "per_zone": per_zone,
    }
    if progress is not None:
        s = np.asarray(progress, float)[on][k != "hard_right"]
        out["outside_hard_max_m"] = _gap_to_hard(course, s) if s.size else None
    return out


def onset_attribution(course, assist, progress, mask=None) -> dict:
    """When assistance starts at each hard-turn zone, lap by lap.

    A lap's onset at zone ``z`` is the first step on the stretch from the end of the previous
    hard-turn zone (cyclically) to the end of ``z`` where assistance switches on (a run that
    began earlier and spills over the previous zone's end is not an onset); its offset is
    that step's arc length [m] from the start of ``z`` (negative: before the zone).

    Args:
        course: the course (``zone_names``, ``hard``, ``zone_s``, ``zone_before``,
            ``zone_after``, ``line.length``).
        assist: ``(laps, T)`` bool, the assistance flag of every step.
        progress: ``(laps, T)`` arc length along the centreline [m] of every step.
        mask: optional ``(laps, T)`` bool, the steps that count (default: all).

    Returns:
        ``{"laps", "early_laps", "onset_m": stats over every zone and lap, "zones": {name:
        {"laps_with_onset", "early_laps", "onset_m"}}}``; ``early_laps`` counts lap-zone
        pairs whose onset lies before the zone.
    """
    length = course.line.length
    assist = np.atleast_2d(np.asarray(assist, bool))
    s = np.mod(np.atleast_2d(np.asarray(progress, float)), length)
    if mask is not None:
        assist = assist & np.atleast_2d(np.asarray(mask, bool))
    rises = assist & ~np.pad(assist, ((0, 0), (1, 0)))[:, :-1]
    hard = np.flatnonzero(np.asarray(course.hard))
    start, end = _zone_bounds(course)
    zones, pooled = {}, []
    for n, z in enumerate(hard):
        prev_end = end[hard[n - 1]]  # the zone itself when it is the only hard one
        span = np.mod(end[z] - prev_end, length) or length
        on = rises & (np.mod(s - prev_end, length) <= span)
        offsets = np.full(assist.shape[0], np.nan)
        for lap in np.flatnonzero(on.any(axis=1)):
            into = np.mod(s[lap, np.argmax(on[lap])] - start[z], length)
            offsets[lap] = into if into <= end[z] - start[z] else into - length
        pooled.append(offsets)
        zones[course.zone_names[z]] = {
            "laps_with_onset": int(np.isfinite(offsets).sum()),
            "early_laps": int(np.sum(offsets < 0)),
            "onset_m": stats(offsets),
        }
    pooled = np.concatenate(pooled) if pooled else np.zeros(0)
    return {
        "laps": int(assist.shape[0]),
        "early_laps": int(np.sum(pooled < 0)),
        "onset_m": {k: v for k, v in stats(pooled).items() if k != "values"},
        "zones": zones,
    }


def _zone_bounds(course) -> tuple[np.ndarray, np.ndarray]:
    """``(start, end)``: every zone's extent along the centreline [m], ``(Z,)`` each."""
    apex = np.asarray(course.zone_s, float)
    return apex - np.asarray(course.zone_before, float), apex + np.asarray(course.zone_after, float)


def _gap_to_hard(course, s) -> float:
    """Largest distance [m] along the centreline from the points ``s`` to a hard-turn zone."""
    length = course.line.length
    hard = np.flatnonzero(np.asarray(course.hard))
    if hard.size == 0:
        return math.inf
    s = np.mod(s, length)[:, None]
    start, end = _zone_bounds(course)
    lo, hi = start[hard], end[hard]
    d_lo = np.mod(lo - s, length)  # ahead of the point to the zone's start
    d_hi = np.mod(s - hi, length)  # behind the point from the zone's end
    return float(np.max(np.min(np.minimum(d_lo, d_hi), axis=1)))

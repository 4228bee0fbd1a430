"""Would a person watching the road call a takeover needed now? Judged from the simulator's state.

The paper's participants were told to intervene "whenever they identify that the learning
agent is in dangerous or under-explored regions" (Appendix C.3). A person watching the road
sees the car about to leave it or hit something, facing the wrong way, or not getting
anywhere; they do not see whether the learner's action is improbable under some expert
(the EGPO rule, kept as ``judgement = "egpo"`` in a profile). This module reads MetaDrive's
ground truth — the ego pose, the reference lane, the road's edges, every other object's pose
and velocity — and answers with reasons.

A takeover is judged needed when any of these holds (each a field of ``DangerJudge``):

- *already in trouble*: the car is in contact with a vehicle, an object or the sidewalk, or
  off the road;
- *about to leave the road*: the car, rolled forward from its pose with a kinematic bicycle
  model under the learner's proposed action (steering held ``steer_hold_s``, then the car keeps
  the heading error to the road it has then, following the road's bends; throttle held), would
  touch the road's edge (the lines MetaDrive calls out-of-road) within ``lookahead_s``, keeping
  ``margin_m``;
- *about to collide*: on the same roll-out, with every other object moving at its current
  velocity, the two footprints would overlap (plus ``margin_m``) within ``lookahead_s``;
- *facing the wrong way*: heading more than ``max_heading_error_deg`` off the reference lane;
- *stuck*: the car's mean speed over the last ``stuck_window_s`` is below ``stuck_speed_ms``
  (it has stood for that long; at an episode's start the window must first fill) and the
  learner's proposed action would not get it going (the roll-out ends below that speed). A
  person waits for a car that is pulling away; judging the window alone would call every
  action "needed" for three seconds after a stop, and the learner could not tell that
  pressing the throttle is what ends it.

The roll-out holds the steering only briefly because a learner's proposal jitters (TD3's
exploration noise): a person extrapolates where the car is heading relative to the road, not a
noisy wheel held for seconds. (Straightening the wheel instead flagged 10 % of the expert's own
steps in bends as "leaving the road"; BENCHMARKS.md has the validation.) Rear-end risk from traffic behind is not the learner's fault and not judged
(objects behind the car are ignored).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

REASONS = ("in_trouble", "leaving_road", "collision", "wrong_way", "stuck")
"""Why a takeover is needed, in the order they are checked (``DangerVerdict.reasons``)."""

# A kinematic model of MetaDrive's default car, fitted to its response (0.1 s steps): a throttle
# of 0.5 adds ~1.4 m/s per second; braking is about twice as strong.
ACCEL_PER_THROTTLE = 2.8
"""m/s^2 at full throttle."""
DECEL_PER_BRAKE = 6.0
"""m/s^2 at full brake (negative throttle)."""


@dataclass(frozen=True)
class DangerVerdict:
    """The judgement at one state: needed or not, and which rules fired."""

    needed: bool
    reasons: tuple[str, ...]
    time_to_edge_s: float
    """Look-ahead time at which the roll-out first touches the road's edge (inf: not within it)."""
    time_to_collision_s: float
    """Look-ahead time of the first footprint overlap with another object (inf: none)."""


@dataclass(frozen=True)
class DangerJudge:
    """The rule set; a profile picks its own look-ahead and caution (agsa/participants/profiles.toml)."""

    lookahead_s: float = 1.5
    """How far ahead (simulated seconds) the person extrapolates the car's motion."""
    steer_hold_s: float = 0.3
    """How long the learner's proposed steering is assumed to be held before the wheel returns."""
    margin_m: float = 0.2
    """Clearance kept from the road's edge and other objects (caution)."""
    max_heading_error_deg: float = 60.0
    """Heading error from the reference lane beyond which the car faces the wrong way."""
    stuck_window_s: float = 3.0
    """Window over which the car must have stood still to count as stuck."""
    stuck_speed_ms: float = 1.0
    """Mean speed (m/s) over the window below which the car is stuck."""
    dt: float = 0.1
    """Control step of the simulator (s); the roll-out's step."""
    object_range_m: float = 60.0
    """Objects farther than this from the car are ignored."""

    def judge(self, env: Any, agent_action: np.ndarray) -> DangerVerdict:
        """Judge the state ``env`` is in, with the learner proposing ``agent_action`` = [steer, throttle]."""
        v = env.vehicle
        reasons: list[str] = []
        if _in_trouble(v):
            reasons.append("in_trouble")
        lane = _reference_lane(v)
        t_edge, t_hit = math.inf, math.inf
        path = self.rollout(v, agent_action, lane)
        if lane is not None:
            t_edge = self._time_to_edge(v, lane, path)
            t_hit = self._time_to_collision(env, v, path)
            if t_edge <= self.lookahead_s:
                reasons.append("leaving_road")
            if t_hit <= self.lookahead_s:
                reasons.append("collision")
            if abs(_heading_error(v, lane)) > math.radians(self.max_heading_error_deg):
                reasons.append("wrong_way")
        if self._stuck(env) and path[-1, 4] < self.stuck_speed_ms:
            reasons.append("stuck")
        return DangerVerdict(bool(reasons), tuple(reasons), t_edge, t_hit)

    # -- the roll-out ------------------------------------------------------------------------
    def rollout(self, v: Any, action: np.ndarray, lane: Any = None) -> np.ndarray:
        """Predicted (t, x, y, heading, speed) of the car's centre, one row per ``dt`` up to the look-ahead."""
        steer, throttle = (float(np.clip(a, -1.0, 1.0)) for a in np.asarray(action, dtype=np.float64)[:2])
        x, y = (float(c) for c in v.position)
        heading, speed = float(v.heading_theta), float(v.speed)
        wheelbase = float(getattr(v, "FRONT_WHEELBASE", 1.05)) + float(getattr(v, "REAR_WHEELBASE", 1.4))
        max_steer = math.radians(float(getattr(v, "max_steering", 40.0)))
        accel = throttle * (ACCEL_PER_THROTTLE if throttle >= 0 else DECEL_PER_BRAKE)
        max_speed = float(getattr(v, "max_speed_m_s", 40.0))
        n = max(1, int(round(self.lookahead_s / self.dt)))
        rows = np.empty((n, 5))
        err: float | None = None  # heading error to the road, fixed when the hold ends
        for i in range(n):
            t = (i + 1) * self.dt
            speed = min(max(0.0, speed + accel * self.dt), max_speed)
            if t <= self.steer_hold_s + 1e-9 or lane is None:
                delta = steer * max_steer if t <= self.steer_hold_s + 1e-9 else 0.0
                # MetaDrive's positive steer turns left (the heading angle grows).
                heading += speed * math.tan(delta) / wheelbase * self.dt
            else:
                lon, _ = lane.local_coordinates(np.array([x, y]))
                road = float(lane.heading_theta_at(lon))
                if err is None:
                    err = _wrap(heading - road)
                heading = road + err
            x += speed * math.cos(heading) * self.dt
            y += speed * math.sin(heading) * self.dt
            rows[i] = (t, x, y, heading, speed)
        return rows

    def _time_to_edge(self, v: Any, lane: Any, path: np.ndarray) -> float:
        """First roll-out time at which the body touches the road's left or right edge."""
        _, lat_now = lane.local_coordinates(v.position)
        left_edge = lat_now - float(v.dist_to_left_side)  # lane frame: lateral grows to the right
        right_edge = lat_now + float(v.dist_to_right_side)
        half_w, half_l = float(v.WIDTH) / 2.0, float(v.LENGTH) / 2.0
        for t, x, y, heading, _ in path:
            lon, lat = lane.local_coordinates(np.array([x, y]))
            err = _wrap(heading - float(lane.heading_theta_at(lon)))
            half_extent = half_w * abs(math.cos(err)) + half_l * abs(math.sin(err))
            if lat - half_extent < left_edge + self.margin_m or lat + half_extent > right_edge - self.margin_m:
                return float(t)
        return math.inf

    def _time_to_collision(self, env: Any, v: Any, path: np.ndarray) -> float:
        """First roll-out time at which the car's footprint meets another object's (both extrapolated)."""
        others = _other_objects(env, v, self.object_range_m)
        if not others:
            return math.inf
        pos = np.array([o[0] for o in others])  # (N, 2)
        vel = np.array([o[1] for o in others])
        half = np.array([o[2] for o in others])  # (N, 2) half length / half width
        x0, y0 = (float(c) for c in v.position)
        h0 = float(v.heading_theta)
        # Only what lies ahead of the car now (front half-plane plus the car's own length).
        ahead = (pos[:, 0] - x0) * math.cos(h0) + (pos[:, 1] - y0) * math.sin(h0) > -float(v.LENGTH) / 2.0
        if not ahead.any():
            return math.inf
        pos, vel, half = pos[ahead], vel[ahead], half[ahead]
        ego_half_l, ego_half_w = float(v.LENGTH) / 2.0, float(v.WIDTH) / 2.0
        for t, x, y, heading, _ in path:
            rel = pos + vel * t - np.array([x, y])
            c, s = math.cos(heading), math.sin(heading)
            lon = rel[:, 0] * c + rel[:, 1] * s
            lat = -rel[:, 0] * s + rel[:, 1] * c
            # Footprints as rectangles aligned with the ego car (others mostly drive along the road);
            # a radius-like allowance covers the other's own orientation.
            hit = (np.abs(lon) < ego_half_l + half[:, 0] + self.margin_m) & (
                np.abs(lat) < ego_half_w + half[:, 1] + self.margin_m
            )
            if hit.any():
                return float(t)
        return math.inf

    def _stuck(self, env: Any) -> bool:
        speeds: Sequence[float] = getattr(env, "speed_history", ())
        n = max(1, int(round(self.stuck_window_s / self.dt)))
        if len(speeds) < n:
            return False
        recent = list(speeds)[-n:]
        return float(np.mean(recent)) < self.stuck_speed_ms


def _in_trouble(v: Any) -> bool:
    flags = ("crash_vehicle", "crash_object", "crash_building", "crash_sidewalk")
    if any(bool(getattr(v, f, False)) for f in flags):
        return True
    return not bool(getattr(v, "on_lane", True)) or bool(getattr(v, "on_yellow_continuous_line", False)) or bool(
        getattr(v, "on_white_continuous_line", False)
    )


def _reference_lane(v: Any) -> Any:
    nav = getattr(v, "navigation", None)
    lanes = getattr(nav, "current_ref_lanes", None) if nav is not None else None
    return lanes[0] if lanes else None


def _heading_error(v: Any, lane: Any) -> float:
    lon, _ = lane.local_coordinates(v.position)
    return _wrap(float(v.heading_theta) - float(lane.heading_theta_at(lon)))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _other_objects(env: Any, ego: Any, max_range: float) -> list[tuple[np.ndarray, np.ndarray, tuple[float, float]]]:
    """(position, velocity, (half length, half width)) of every object near the ego car."""
    engine = getattr(ego, "engine", None)
    if engine is None:
        return []
    out = []
    ego_pos = np.asarray(ego.position, dtype=np.float64)
    for obj in engine.get_objects().values():
        if obj is ego or not hasattr(obj, "position"):
            continue
        try:
            p = np.asarray(obj.position, dtype=np.float64)[:2]
        except (AttributeError, TypeError, ValueError):
            continue
        if float(np.hypot(*(p - ego_pos))) > max_range:
            continue
        vel = np.asarray(getattr(obj, "velocity", (0.0, 0.0)), dtype=np.float64).reshape(-1)[:2]
        if vel.shape != (2,) or not np.all(np.isfinite(vel)):
            vel = np.zeros(2)
        half = (float(getattr(obj, "LENGTH", 1.0)) / 2.0, float(getattr(obj, "WIDTH", 1.0)) / 2.0)
        out.append((p, vel, half))
    return out

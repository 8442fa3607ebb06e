"""The target's recent motion: prediction of the next position, the search window and the motion
gate sized from the predicted speed, and the turn of the motion (which also turns the marker).

The prediction extrapolates the last found position at a constant speed and turn rate (the
velocity rotated by the last turn every frame); the turn is measured between the last two
frame-to-frame velocities when both are fast enough for their directions to mean something (at
least ``moving_radii`` marker radii per frame), else it is 0 (constant velocity). A robot on a
curve, or any rigid body turning steadily, moves so. A target moving 50 px per frame on a curve of a few hundred pixels
is mispredicted by ~30 px at constant velocity (the synthetic hard case), by ~1 px at constant
turn rate.
"""
from __future__ import annotations

import math

from pipeline.tracking.params import TrackingParams

_MAX_TURN_RAD = math.radians(60.0)   # a larger turn per frame is taken for noise, not a turn


class MotionModel:
    """The target's motion state, from which its position in the next frame is predicted.

    The state is the last found position, the velocity there (px per frame of the pass: a pass
    runs forwards or backwards from the key frame) and the turn of the velocity per frame.
    Between found frames the state is propagated (dead reckoning at the last speed and turn
    rate), so a target found again after a few hidden frames keeps its velocity: the chord
    between two positions a few frames apart on a curve is not it.

    Parameters
    ----------
    frame, u, v : the key frame and the marked position (px).
    radius_px : the marker's radius (px), the unit of the motion thresholds.
    """

    def __init__(self, frame: int, u: float, v: float, radius_px: float):
        self.frame, self.u, self.v = frame, u, v         # the last found position
        self.vel: tuple[float, float] | None = None      # px per frame of the pass, at `frame`
        self.turn = 0.0                                  # rad per frame
        self.radius_px = radius_px
        self.lost_since_found = False
        self.last_frame = frame      # the last frame processed (found or lost)

    # ---------------------------------------------------------------- bookkeeping
    def found(self, frame: int, u: float, v: float, params: TrackingParams) -> None:
        """Update the state with the target found at ``(u, v)`` in ``frame``."""
        n = abs(frame - self.frame)
        if n == 1:
            new = (u - self.u, v - self.v)
            fast = params.moving_radii * self.radius_px
            if self.vel is not None and min(math.hypot(*self.vel), math.hypot(*new)) >= fast:
                a_u, a_v = self.vel
                turn = math.atan2(a_u * new[1] - a_v * new[0], a_u * new[0] + a_v * new[1])
                self.turn = turn if abs(turn) <= _MAX_TURN_RAD else 0.0
            else:
                self.turn = 0.0
            self.vel = new
        elif self.vel is not None and n > 1 and n <= params.motion_memory_frames:
            self.vel = self._propagated_velocity(n)    # the turn rate is kept
        elif n > 1:   # no motion known (or forgotten): the chord's mean velocity, no turn
            self.vel = ((u - self.u) / n, (v - self.v) / n)
            self.turn = 0.0
        self.frame, self.u, self.v = frame, u, v
        self.lost_since_found = False
        self.last_frame = frame

    def lost(self, frame: int | None = None) -> None:
        self.lost_since_found = True
        if frame is not None:
            self.last_frame = frame

    def missed(self, frame: int) -> int:
        """Frames between the last found one and ``frame``, exclusive."""
        return max(abs(frame - self.frame) - 1, 0)

    def knows_motion(self, frame: int, params: TrackingParams) -> bool:
        """A velocity is known, from a found frame at most ``motion_memory_frames`` ago."""
        return self.vel is not None and self.missed(frame) < params.motion_memory_frames

    # ---------------------------------------------------------------- motion
    def _propagated_velocity(self, n: int) -> tuple[float, float]:
        du, dv = self.vel
        c, s = math.cos(self.turn * n), math.sin(self.turn * n)
        return c * du - s * dv, s * du + c * dv

    def speed_px(self, frame: int, params: TrackingParams) -> float:
        """Predicted motion per frame (px), 0 when the motion is not known."""
        if not self.knows_motion(frame, params):
            return 0.0
        return math.hypot(*self.vel)

    def moving(self, frame: int, params: TrackingParams) -> bool:
        """The recent motion says the target is moving (``moving_radii`` radii per frame)."""
        return self.speed_px(frame, params) >= params.moving_radii * self.radius_px

    def position_at(self, frame: int, params: TrackingParams) -> tuple[float, float]:
        """Predicted position (px) at ``frame`` (in the pass's direction from the last found)."""
        if self.vel is None:
            return self.u, self.v
        n = abs(frame - self.frame)
        u, v = self.u, self.v
        if self.turn == 0.0:
            return u + self.vel[0] * n, v + self.vel[1] * n
        for k in range(1, n + 1):   # the velocity turns by `turn` every frame
            du, dv = self._propagated_velocity(k)
            u, v = u + du, v + dv
        return u, v

    def predict(self, frame: int, params: TrackingParams) -> tuple[float, float, float]:
        """(u, v, search radius) for ``frame``: ``reacquire_radius_px`` in the first frame
        after the key frame (no motion known yet); after a loss the motion gate (at least
        ``reacquire_radius_px``) while the motion is known, ``math.inf`` (re-detection over
        the whole frame) once it is forgotten; else sized from the predicted speed."""
        u, v = self.position_at(frame, params)
        if self.vel is None and not self.lost_since_found:
            return u, v, params.reacquire_radius_px
        if not self.knows_motion(frame, params):
            return u, v, math.inf
        if self.lost_since_found:   # while the motion is known, the target is near it
            return u, v, max(params.reacquire_radius_px, self.gate_px(frame, params))
        return u, v, max(params.search_radius_px,
                         params.search_speed_frac * self.speed_px(frame, params))

    def gate_px(self, frame: int, params: TrackingParams) -> float:
        """Largest plausible distance (px) of the target from the prediction at ``frame``.

        It grows with the frames missed since the last found one, also once the motion is
        forgotten (``motion_memory_frames``): the search then covers the whole frame, but the
        target can only have gone so far at a bounded speed from where it was last seen, so a
        match beyond the gate is taken only if it reaches ``far_match_score``. Without that
        bound a look-alike anywhere in the frame scoring ``reacquire_score`` took the track
        after a few hidden frames, and the real marker, reappearing, was then out of the
        gate around the look-alike (the occluded drive: a 3 px marker moving 0.65 px per
        frame handed to a look-alike 60 px away after 6 hidden frames). Only with no motion
        ever measured (lost in the first frame after the key frame) is there no bound.
        """
        if self.vel is None:
            return math.inf          # no motion known: the widened search decides
        n_missed = self.missed(frame)
        speed = math.hypot(*self.vel)   # the last measured speed, also once forgotten
        return (self.radius_px * (params.jump_gate_radii + params.jump_gate_growth_radii * n_missed)
                + params.gate_speed_frac * speed * (1 + n_missed))

    def last_position(self) -> tuple[int, float, float]:
        return self.frame, self.u, self.v

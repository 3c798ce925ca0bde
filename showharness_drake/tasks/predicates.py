"""Success predicates shared by the tasks, over simulator ground truth: an
object at rest on a receptacle, the gripper let go of it and clear."""

from __future__ import annotations

import numpy as np

from showharness_drake.tasks.catalogue import ObjectInfo, ReceptacleInfo
from showharness_drake.tasks.task_types import WorldState


def resting_in(state: WorldState, obj: ObjectInfo, receptacle: ReceptacleInfo,
               max_speed: float = 0.03) -> bool:
    """`obj` lies on `receptacle`'s support surface, inside its usable radius,
    and has come to rest (not held above it, not on the rim, not outside)."""
    centre = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    X_rec = state.poses[receptacle.body]
    if receptacle.half_extent is not None:
        d = X_rec.inverse() @ centre
        inside = abs(d[0]) <= receptacle.half_extent[0] and abs(d[1]) <= receptacle.half_extent[1]
    else:
        d = centre - X_rec.translation()
        inside = float(np.hypot(d[0], d[1])) <= receptacle.radius
    height = d[2] - receptacle.surface      # centre above the support surface
    # Upright the centre is half_height up; tipped over it may sit higher or lower.
    h = obj.half_height
    lying = 0.4 * h - 0.006 <= height <= 2.0 * h + 0.01
    return inside and lying and state.speeds[obj.body] <= max_speed


def gripper_released_and_clear(state: WorldState, obj: ObjectInfo, *, clearance: float = 0.015,
                               open_fraction: float = 0.85) -> bool:
    """Fingers open and the tool centre above the object's top, or away from it."""
    if state.gripper_width < open_fraction * state.gripper_open_width:
        return False
    p_tcp = state.tcp.translation()
    p_obj = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    above = p_tcp[2] - (p_obj[2] + obj.half_height) >= clearance
    away = float(np.hypot(*(p_tcp[:2] - p_obj[:2]))) >= 0.08
    return above or away

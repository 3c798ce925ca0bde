"""Rotation arithmetic of the continuous-action export, in plain numpy so it
also runs where Drake is not installed (bench/check_lerobot_export.py in a
lerobot environment). tests/test_dense_export.py holds it to Drake's."""

from __future__ import annotations

import numpy as np


def rotation_matrix(rpy) -> np.ndarray:
    """Drake's RollPitchYaw convention: R = Rz(yaw) Ry(pitch) Rx(roll). Plain
    numpy, so the export runs where Drake is not installed (a lerobot venv)."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle, rad) of a rotation matrix, by
    way of its unit quaternion (well-conditioned at every angle)."""
    trace = np.trace(R)
    k = int(np.argmax([trace, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = np.sqrt(1.0 + trace) / 2
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4 * w)
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        v = np.zeros(3)
        v[i] = np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[m, m], 0.0)) / 2
        w = (R[m, j] - R[j, m]) / (4 * v[i])
        v[j] = (R[j, i] + R[i, j]) / (4 * v[i])
        v[m] = (R[m, i] + R[i, m]) / (4 * v[i])
    if w < 0:
        w, v = -w, -v
    norm = np.linalg.norm(v)
    return v * (2 * np.arctan2(norm, w) / norm) if norm > 1e-12 else 2 * v

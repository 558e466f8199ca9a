"""Small quaternion helpers (w, x, y, z order, unit quaternions) shared by the simulators and the experts."""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
#: The gripper pointing straight down (a half turn about x): the reference hemisphere of ``tcp_quat``.
POINTING_DOWN = np.array([0.0, 1.0, 0.0, 0.0])


def canonical_quat(quat: np.ndarray, reference: np.ndarray = IDENTITY) -> np.ndarray:
    """``quat`` as float64, signed to lie in ``reference``'s hemisphere (q and -q are one rotation).

    The sign flips only for orientations half a turn away from ``reference``,
    so observations near it stay continuous.
    """
    quat = np.asarray(quat, dtype=np.float64)
    return -quat if float(np.dot(quat, reference)) < 0 else quat


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q``."""
    return quat_multiply(quat_multiply(q, np.array([0.0, *v])), quat_conjugate(q))[1:]


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])


def rotation_between(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rotation vector (base frame) that turns orientation ``current`` into ``target``."""
    delta = quat_multiply(target, quat_conjugate(current / np.linalg.norm(current)))
    if delta[0] < 0:
        delta = -delta
    sin_half = np.linalg.norm(delta[1:])
    if sin_half < 1e-9:
        return np.zeros(3)
    return 2.0 * np.arctan2(sin_half, delta[0]) * delta[1:] / sin_half


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """The unit quaternion (w >= 0) of the rotation matrix ``m``."""
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    return canonical_quat(q / np.linalg.norm(q))

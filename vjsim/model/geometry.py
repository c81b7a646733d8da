"""Poses as 4×4 homogeneous float64 arrays, angle wrapping and the KUKA A, B, C convention.

Conventions: ``T_a_b`` is the pose of frame b in frame a, so ``T_a_c = T_a_b @ T_b_c``; batch axes
come first, ``(..., 4, 4)``. Lengths in metres, angles in radians unless a name says ``_deg``.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

TWO_PI = 2.0 * np.pi


def wrap_angle(x: np.ndarray | float) -> np.ndarray:
    """Angles [rad] mapped into (−π, π], any shape."""
    x = np.asarray(x, dtype=float)
    return x - TWO_PI * np.ceil((x - np.pi) / TWO_PI)


def unwrap(path: np.ndarray, axis: int = -2) -> np.ndarray:
    """Angles [rad] made continuous along ``axis``: every step brought into [−π, π]."""
    path = np.asarray(path, dtype=float)
    step = np.diff(path, axis=axis)
    step -= TWO_PI * np.round(step / TWO_PI)
    first = np.take(path, [0], axis=axis)
    return np.concatenate([first, first + np.cumsum(step, axis=axis)], axis=axis)


def pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Homogeneous poses ``(..., 4, 4)`` from rotations ``(..., 3, 3)`` and translations ``(..., 3)`` [m]."""
    rotation = np.asarray(rotation, dtype=float)
    translation = np.asarray(translation, dtype=float)
    batch = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = rotation
    T[..., :3, 3] = translation
    T[..., 3, 3] = 1.0
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid poses ``(..., 4, 4)``."""
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return pose(R, -np.einsum("...ij,...j->...i", R, T[..., :3, 3]))


def rot_x(angle: np.ndarray | float) -> np.ndarray:
    """Rotations about x ``(..., 3, 3)`` for angles ``(...)`` [rad]."""
    return Rotation.from_euler("x", np.ravel(angle)[:, None]).as_matrix().reshape(np.shape(angle) + (3, 3))


def rot_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotations about z ``(..., 3, 3)`` for angles ``(...)`` [rad]."""
    return Rotation.from_euler("z", np.ravel(angle)[:, None]).as_matrix().reshape(np.shape(angle) + (3, 3))


def abc_to_matrix(abc: np.ndarray) -> np.ndarray:
    """KUKA A, B, C ``(..., 3)`` [rad] to rotation matrices: R = Rz(A)·Ry(B)·Rx(C)."""
    abc = np.asarray(abc, dtype=float)
    flat = Rotation.from_euler("ZYX", abc.reshape(-1, 3)).as_matrix()
    return flat.reshape(abc.shape[:-1] + (3, 3))


def matrix_to_abc(R: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` to KUKA A, B, C ``(..., 3)`` [rad], B in [−π/2, π/2].

    At gimbal lock (B = ±90°) only A ∓ C is defined; scipy then sets C = 0 and the round trip
    through :func:`abc_to_matrix` still reproduces the matrix.
    """
    R = np.asarray(R, dtype=float)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("ZYX")
    return flat.reshape(R.shape[:-2] + (3,))


def norm3(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """√(x² + y² + z²) of a vector's three components (any shape): the same bits as
    ``np.linalg.norm`` over a last axis of 3, several times cheaper than that short reduction."""
    return np.sqrt(x * x + y * y + z * z)


def rotation_angle_between(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle [rad] of the relative rotation Raᵀ·Rb, shapes ``(..., 3, 3)`` → ``(...)``.

    Computed from the skew part and the trace with atan2, accurate for tiny angles too.
    """
    D = np.einsum("...ji,...jk->...ik", Ra, Rb)
    x, y, z = D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]
    trace = D[..., 0, 0] + D[..., 1, 1] + D[..., 2, 2]
    return np.arctan2(0.5 * norm3(x, y, z), 0.5 * (trace - 1.0))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) ``(..., 4)`` of rotation matrices ``(..., 3, 3)`` (MuJoCo's order)."""
    R = np.asarray(R, dtype=float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return np.roll(xyzw, 1, axis=-1).reshape(R.shape[:-2] + (4,))


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a quaternion (w, x, y, z)."""
    return Rotation.from_quat(np.roll(np.asarray(quat, dtype=float), -1)).as_matrix()

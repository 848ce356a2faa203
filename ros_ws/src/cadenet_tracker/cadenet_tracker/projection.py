"""
Camera motion in the tracker (BoT-SORT's camera-motion compensation), ROS-free.

Track states and covariances, and measurements, moved by the 2x3 affine that maps one frame's pixels to the next
(centre by the affine, rates by its linear part, the height by its scale only where asked), and the linear step
from one frame to the next that the history re-runs.
"""
from __future__ import annotations

import math

import numpy as np

from cadenet_tracker.config import TrackerConfig
from cadenet_tracker.kalman import MIN_ASPECT, MIN_HEIGHT, STATE_SIZE

IDENTITY_MOTION = np.eye(2, 3)


def is_identity(affine: np.ndarray) -> bool:
    """Return whether a 2x3 affine moves nothing (to 1e-9)."""
    return bool(np.abs(np.asarray(affine, np.float64) - IDENTITY_MOTION).max() < 1e-9)


def warp_states(x: np.ndarray, P: np.ndarray, affine: np.ndarray, heights: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
    """
    Move states x (N, 7), P (N, 7, 7) by the camera motion ``affine`` (2x3, previous frame px -> this frame px).

    The centre moves by the affine, the centre's rates by its linear part L, the height scales by s = sqrt|det L|
    (the aspect and its rate are unchanged; with ``heights`` False the height too); P becomes J P J^T with J the
    same linear map (BoT-SORT's GMC).
    """
    if len(x) == 0:
        return x.copy(), P.copy()
    A = np.asarray(affine, np.float64)
    L, t = A[:, :2], A[:, 2]
    s = math.sqrt(abs(L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0]))
    x = x.copy()
    x[:, 0:2] = x[:, 0:2] @ L.T + t
    x[:, 4:6] = x[:, 4:6] @ L.T
    s = s if heights else 1.0
    x[:, 3] *= s
    J = np.eye(STATE_SIZE)
    J[0:2, 0:2] = J[4:6, 4:6] = L
    J[3, 3] = s
    return x, J @ P @ J.T


def frame_step(dt: float, motion: np.ndarray | None, config: TrackerConfig) -> tuple:
    """
    Return the linear map of predicting ``dt`` s and moving by the camera motion (``propagate`` applies it).

    x' = T x + o and P' = T P T^T + h^2 Qh + Qc with T = J F (J: the camera motion's Jacobian, the identity without
    one) and J Q J^T split into its box-height-scaled and constant parts, which are the same for every track:
    (T, T^T, o, Qh, Qc, dt, config). The history caches it per frame.
    """
    J = np.eye(STATE_SIZE)
    offset = np.zeros(STATE_SIZE)
    if motion is not None:
        A = np.asarray(motion, np.float64)
        L = A[:, :2]
        J[0:2, 0:2] = J[4:6, 4:6] = L
        J[3, 3] = math.sqrt(abs(L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0])) if config.camera_motion_scale else 1.0
        offset[0:2] = A[:, 2]
    # T = J F with F = I + dt (rates onto cx, cy, a): J's rate columns plus dt times its cx, cy, a columns (each entry
    # one term, as the product gives it, without a 7x7 product).
    T = J.copy()
    T[:, 4:7] += dt * J[:, 0:3]
    qp, qv = config.process_noise_position ** 2, config.process_noise_velocity ** 2
    qa = config.process_noise_aspect ** 2
    dt_abs = abs(dt)
    Qh = (J * (np.array([qp, qp, 0.0, qp, qv, qv, 0.0]) * dt_abs)) @ J.T
    Qc = (J * (np.array([0.0, 0.0, qa, 0.0, 0.0, 0.0, qa]) * dt_abs)) @ J.T
    return T, np.ascontiguousarray(T.T), offset, Qh, Qc, dt, config


def propagate(x: np.ndarray, P: np.ndarray, dt: float, config: TrackerConfig,
              motion: np.ndarray | None = None, step: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Predict ``dt`` s and move by the camera motion in one linear map (what kalman_predict then warp_states give).

    ``step`` is :func:`frame_step`'s map of (dt, motion, config), when cached.
    """
    if len(x) == 0:
        return x.copy(), P.copy()
    T, Tt, offset, Qh, Qc, _, _ = step if step is not None else frame_step(dt, motion, config)
    h2 = np.maximum(x[:, 3], MIN_HEIGHT) ** 2
    x_new = x @ Tt + offset
    P_new = T @ P @ Tt + h2[:, None, None] * Qh + Qc
    x_new[:, 3] = np.maximum(x_new[:, 3], MIN_HEIGHT)
    x_new[:, 2] = np.maximum(x_new[:, 2], MIN_ASPECT)
    return x_new, P_new


def warp_measurements(z: np.ndarray, affine: np.ndarray, heights: bool = True) -> np.ndarray:
    """Move measurements [cx, cy, a, h] (N, 4) by the camera motion (centre by the affine, h by its scale)."""
    A = np.asarray(affine, np.float64)
    z = np.array(z, np.float64, copy=True)
    z[:, 0:2] = z[:, 0:2] @ A[:, :2].T + A[:, 2]
    if heights:
        z[:, 3] *= math.sqrt(abs(np.linalg.det(A[:, :2])))
    return z

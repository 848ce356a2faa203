"""
The tracker's batched Kalman filter over every track at once, ROS-free.

State ``x = [cx, cy, a, h, vcx, vcy, va]`` ((N, 7), covariances (N, 7, 7)), measurements ``[cx, cy, a, h]``; time in
s, process noise variance ``(q * h)^2 * dt`` and measurement std ``measurement_noise * h`` (scale-invariant, in box
heights). The vectorised equations are tested against filterpy's ``KalmanFilter``.
"""
from __future__ import annotations

import numpy as np

from cadenet_tracker.config import TrackerConfig

EYE4 = np.eye(4)


STATE_SIZE = 7  # [cx, cy, a, h, vcx, vcy, va]


MEASUREMENT_SIZE = 4  # [cx, cy, a, h]


NO_MEASUREMENT = 1e30  # variance standing for "no measurement": a gain of zero to double precision


MIN_HEIGHT = 1.0  # px; a predicted box never shrinks below this


MIN_ASPECT = 0.02


def boxes_to_measurements(boxes: np.ndarray) -> np.ndarray:
    """Convert xyxy (N, 4) to [cx, cy, a = w / h, h] (N, 4)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    # Written into one array (no per-column stack): the tracker converts small arrays several times a frame.
    z = np.empty_like(boxes)
    np.add(boxes[:, :2], boxes[:, 2:], out=z[:, :2])
    z[:, :2] *= 0.5
    np.subtract(boxes[:, 3], boxes[:, 1], out=z[:, 3])
    np.subtract(boxes[:, 2], boxes[:, 0], out=z[:, 2])
    z[:, 2] /= z[:, 3]
    return z


def states_to_boxes(x: np.ndarray) -> np.ndarray:
    """[cx, cy, a, h, ...] (N, >=4) -> xyxy (N, 4)."""
    x = np.asarray(x, np.float64).reshape(-1, x.shape[-1])
    half = np.empty((len(x), 2))
    np.maximum(x[:, 3], MIN_HEIGHT, out=half[:, 1])
    np.maximum(x[:, 2], MIN_ASPECT, out=half[:, 0])
    half[:, 0] *= half[:, 1]
    half *= 0.5
    boxes = np.empty((len(x), 4))
    np.subtract(x[:, :2], half, out=boxes[:, :2])
    np.add(x[:, :2], half, out=boxes[:, 2:])
    return boxes


def paired_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the IoU of boxes paired by broadcasting (..., 4) against (..., 4)."""
    ix = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    iy = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = ix * iy
    union = ((a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
             + (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1]) - inter)
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def transition_matrix(dt: float) -> np.ndarray:
    """Constant velocity: cx, cy and a move with their rates; h has none (the paper's 7-state)."""
    F = np.eye(STATE_SIZE)
    F[0, 4] = F[1, 5] = F[2, 6] = dt
    return F


def process_noise(config: TrackerConfig, heights: np.ndarray, dt: float) -> np.ndarray:
    """Diagonal Q (N, 7) for a step of ``dt`` s: variances grow linearly with dt."""
    h2 = np.maximum(np.asarray(heights, np.float64), MIN_HEIGHT) ** 2
    qp, qv = config.process_noise_position ** 2, config.process_noise_velocity ** 2
    qa = config.process_noise_aspect ** 2
    dt = abs(dt)
    # The h-scaled variances and the aspect's constant ones, as one product and one sum (no per-column stack).
    return h2[:, None] * (np.array([qp, qp, 0.0, qp, qv, qv, 0.0]) * dt) + np.array([0, 0, qa, 0, 0, 0, qa]) * dt


def measurement_noise(config: TrackerConfig, heights: np.ndarray, scale) -> np.ndarray:
    """Diagonal R (N, 4); ``scale`` multiplies the stds (per-stream trust)."""
    h = np.maximum(np.asarray(heights, np.float64), MIN_HEIGHT)
    scale2 = np.asarray(scale, np.float64) ** 2  # a scalar or one per row
    m, ma = config.measurement_noise ** 2, config.measurement_noise_aspect ** 2
    R = np.empty((len(h), MEASUREMENT_SIZE))
    R[:, 0] = h * h * scale2 * m
    R[:, 1] = R[:, 3] = R[:, 0]
    R[:, 2] = scale2 * ma
    return R


def initial_state(config: TrackerConfig, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State and covariance of tracks started from measurements z (N, 4): zero velocity, wide prior."""
    n = len(z)
    x = np.zeros((n, STATE_SIZE))
    x[:, :4] = z
    h = np.maximum(z[:, 3], MIN_HEIGHT)
    sp = (2.0 * config.measurement_noise * h) ** 2
    sv = (config.initial_velocity_std * h) ** 2
    sa = (2.0 * config.measurement_noise_aspect) ** 2
    diag = np.stack([sp, sp, np.full(n, sa), sp, sv, sv, np.full(n, sa)], axis=1)
    P = np.zeros((n, STATE_SIZE, STATE_SIZE))
    P[:, np.arange(STATE_SIZE), np.arange(STATE_SIZE)] = diag
    return x, P


def kalman_predict(x: np.ndarray, P: np.ndarray, dt: float, config: TrackerConfig,
                   damping: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Predict x (N, 7), P (N, 7, 7) ``dt`` s forward: x' = F x, P' = F P F^T + Q(dt)."""
    if len(x) == 0:
        return x.copy(), P.copy()
    # F = I + dt E (E moves the rates onto cx, cy, a): F P F^T as two slice additions instead of two 7x7 products.
    x_new = x.copy()
    x_new[:, 0:3] += dt * x[:, 4:7]
    P_new = P.copy()
    P_new[:, 0:3, :] += dt * P[:, 4:7, :]
    P_new[:, :, 0:3] += dt * P_new[:, :, 4:7]
    P_new[:, np.arange(STATE_SIZE), np.arange(STATE_SIZE)] += process_noise(config, x[:, 3], dt)
    if damping is not None:
        # Velocity decay as an extra linear map on the rates, applied to mean and covariance alike.
        d = np.ones((len(x), STATE_SIZE))
        d[:, 4:] = damping[:, None]
        x_new *= d
        P_new *= d[:, :, None] * d[:, None, :]
    # Keep the box physical: a shrinking height or aspect stops at a floor (SORT zeroes ds likewise).
    x_new[:, 3] = np.maximum(x_new[:, 3], MIN_HEIGHT)
    x_new[:, 2] = np.maximum(x_new[:, 2], MIN_ASPECT)
    return x_new, P_new


def kalman_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R_diag: np.ndarray, gain: bool = False):
    """
    Apply the standard update with H = [I4 0]: K = P H^T S^-1, x += K (z - Hx), P = (I - K H) P (symmetrised).

    Returns (x, P), and K (N, 7, 4) too with ``gain``.
    """
    if len(x) == 0:
        return (x.copy(), P.copy(), np.zeros((0, STATE_SIZE, MEASUREMENT_SIZE))) if gain else (x.copy(), P.copy())
    HP = P[:, :4, :]
    S = HP[:, :, :4] + R_diag[:, :, None] * EYE4
    # K^T = S^-1 (P H^T)^T = S^-1 H P (P symmetric), S symmetric positive definite.
    Kt = np.linalg.solve(S, HP)
    x_new = x + np.einsum("nji,nj->ni", Kt, z - x[:, :4])
    P_new = P - np.swapaxes(Kt, 1, 2) @ HP
    P_new += np.swapaxes(P_new, 1, 2)
    P_new *= 0.5
    return (x_new, P_new, np.swapaxes(Kt, 1, 2)) if gain else (x_new, P_new)

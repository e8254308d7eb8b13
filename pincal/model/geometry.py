"""Small rigid-geometry helpers on plain arrays (no Pinocchio, no OpenCV)."""

from __future__ import annotations

import numpy as np


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """world_T_camera (4, 4) of an OpenCV camera (z forward, x right, y down) at ``eye`` [m]
    looking at ``target``, with the world's ``up`` pointing up in the image."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, (1.0, 0.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def board_points(cols: int, rows: int, square: float) -> np.ndarray:
    """Inner corners (cols * rows, 3) of a board in its own frame [m], in the order of
    docs/spec.md section 1: corner k at (square * (k % cols), square * (k // cols), 0)."""
    k = np.arange(cols * rows)
    return np.stack([square * (k % cols), square * (k // cols), np.zeros(k.size)], axis=1)


def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x (3, 3): skew(v) @ w = v x w."""
    x, y, z = np.asarray(v, float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) nearest to a 3x3 matrix in the Frobenius norm: U diag(1, 1, d) V^T of
    M = U S V^T, d = det(U V^T)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) minimising sum |R a_i - b_i|^2 over rows a_i, b_i (already centred)."""
    return nearest_rotation(np.asarray(b, float).T @ np.asarray(a, float))


def rigid_fit(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The rigid transform G (4, 4) minimising sum |G p_i - q_i|^2 over rows of P and Q (N, 3):
    the rotation by :func:`kabsch` of the centred points, the translation taking P's centroid
    onto Q's."""
    P, Q = np.asarray(P, float), np.asarray(Q, float)
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    G = np.eye(4)
    G[:3, :3] = kabsch(P - pc, Q - qc)
    G[:3, 3] = qc - G[:3, :3] @ pc
    return G


def chordal_mean(Ts: np.ndarray) -> np.ndarray:
    """Chordal mean (4, 4) of rigid transforms (N, 4, 4): the rotation nearest (Frobenius) to
    the mean rotation matrix, the mean translation. For transforms that differ by a few
    degrees it agrees with the geodesic mean to second order in their spread."""
    Ts = np.asarray(Ts, float)
    out = np.eye(4)
    out[:3, :3] = nearest_rotation(Ts[:, :3, :3].mean(axis=0))
    out[:3, 3] = Ts[:, :3, 3].mean(axis=0)
    return out


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def inverts(T: np.ndarray) -> np.ndarray:
    """Inverses (N, 4, 4) of rigid transforms (N, 4, 4)."""
    T = np.asarray(T, dtype=float)
    out = np.zeros_like(T)
    Rt = np.transpose(T[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def without_rigid_motion(P: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Displacement fields D (3N, k) of points P (N, 3) less their best rigid motion
    (v + w x p, least squares): what is left after the rigid alignment of two point sets, to
    first order. Rows are (x, y, z) of point 0, then point 1, ..."""
    P = np.asarray(P, float)
    N = len(P)
    R = np.zeros((3 * N, 6))
    for k, p in enumerate(P):
        R[3 * k:3 * k + 3, :3] = np.eye(3)
        R[3 * k:3 * k + 3, 3:] = [[0.0, p[2], -p[1]], [-p[2], 0.0, p[0]], [p[1], -p[0], 0.0]]
    Qr, _ = np.linalg.qr(R)
    return D - Qr @ (Qr.T @ D)

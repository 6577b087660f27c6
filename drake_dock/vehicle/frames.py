"""Frames of the robot, camera and station; the docked pose; twist adjoints (5.7)-(5.10).

Monogram notation (Drake's): ``X_AB`` is the pose of frame B in frame A, ``R_AB`` its rotation,
``p_AB`` its translation. Frames: W (map, ENU, z up), B (robot base, +x forward, z up),
C (camera link, eq. (3.1): +x along the viewing direction), O (camera optical frame: +x right,
+y down, +z along the view; this is Drake's RgbdSensor frame), S (station: +x out of its docking
face, z up, origin on the floor below the frame's centre).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

# Eq. (3.1): camera link in the base frame: yawed 180 deg, 0.1 m behind the centre, 0.5 m up.
X_BC_MATRIX = np.array(
    [[-1.0, 0.0, 0.0, -0.1], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 1.0]]
)
# Optical frame in the camera link frame: z_O = x_C, x_O = -y_C, y_O = -z_C.
R_CO_MATRIX = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def X_BC() -> RigidTransform:
    """Pose of the camera link C in the base B, eq. (3.1)."""
    return RigidTransform(X_BC_MATRIX)


def X_CO() -> RigidTransform:
    """Pose of the optical frame O in the camera link C (pure rotation)."""
    return RigidTransform(RotationMatrix(R_CO_MATRIX), np.zeros(3))


def X_BO() -> RigidTransform:
    """Pose of the optical frame O in the base B: where Drake's RgbdSensor sits."""
    return X_BC() @ X_CO()


def pose_from_planar(x: float, y: float, yaw: float) -> RigidTransform:
    """Pose in the map of a frame on the floor (z = 0) at (x, y) whose +x heads along ``yaw``
    [rad]: the robot base B or the station S (its docking face points along its +x). The inverse
    of :func:`planar_from_pose` for such frames."""
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, 0.0])


def planar_from_pose(X: RigidTransform) -> np.ndarray:
    """(x, y, yaw) of a pose, yaw the heading of its x axis projected on the floor."""
    R = X.rotation().matrix()
    return np.array([X.translation()[0], X.translation()[1], np.arctan2(R[1, 0], R[0, 0])])


def upright_pose(X: RigidTransform) -> RigidTransform:
    """The pose on the floor (z = 0, rotated about z only) with the planar part of ``X``."""
    return pose_from_planar(*planar_from_pose(X))


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, the cross-product matrix."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def twist_adjoint(X_AB: RigidTransform | np.ndarray) -> np.ndarray:
    """Ad(X_AB), eq. (5.9), for twists ordered [v; w].

    Maps a twist of a body expressed at/in frame B to the same motion expressed at/in frame A:
    ``xi_A = Ad(X_AB) xi_B`` with ``Ad = [[R, [p]x R], [0, R]]`` for the [v; w] ordering. (The
    thesis's (5.9) prints the [w; v]-ordered form; both are the same operator.)
    """
    T = X_AB.GetAsMatrix4() if isinstance(X_AB, RigidTransform) else np.asarray(X_AB)
    R, p = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[:3, 3:] = skew(p) @ R
    Ad[3:, 3:] = R
    return Ad


def optical_twist_from_planar_velocity(yaw: float, v_W: np.ndarray, omega_z: float) -> np.ndarray:
    """Camera twist [v; w] of the optical frame, expressed in O, from the base's planar motion.

    The chain (5.7)-(5.10): the base moves with linear velocity v_W (map frame, of its origin) and
    yaw rate omega_z; the optical frame's origin moves with v_W + w x p_WO-offset. Returned in O's
    axes, as the interaction matrix (2.9) expects.
    """
    R_WB = RotationMatrix.MakeZRotation(yaw).matrix()
    X_BO_ = X_BO()
    R_BO, p_BO = X_BO_.rotation().matrix(), X_BO_.translation()
    w_W = np.array([0.0, 0.0, omega_z])
    v_WBo = np.array([v_W[0], v_W[1], 0.0])
    # Velocity of the optical origin in W: v_B + w x (R_WB p_BO).
    v_WO = v_WBo + np.cross(w_W, R_WB @ p_BO)
    R_OW = (R_WB @ R_BO).T
    return np.concatenate([R_OW @ v_WO, R_OW @ w_W])

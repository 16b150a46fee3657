"""The one place where deckland's NED frame meets viser's scene frame.

deckland (see :mod:`deckland.shared.messages`) works in **NED**: north-east-down, metres, about the RTK origin.
The viser scene uses ``+z`` up (``scene.set_up_direction("+z")``) and we lay it out as **ENU**:
``x = east, y = north, z = up``. Every position, velocity and attitude goes through the functions below
before it reaches the scene; nothing else in the ground station swaps axes.

The NED -> ENU change of axes is the proper rotation ``M = [[0,1,0],[1,0,0],[0,0,-1]]`` (a half turn about
the bisector of north and east), quaternion ``(w, x, y, z) = (0, 1/sqrt2, 1/sqrt2, 0)``.
Scene nodes that carry a body (vehicle, ship) take the quaternion ``M * R_ned_body`` so that their
children are drawn in the body's own axes (vehicle: body FRD; ship: forward-starboard-down).
"""

from __future__ import annotations

import math

import numpy as np

Quat = tuple[float, float, float, float]  # (w, x, y, z)

_S = math.sqrt(0.5)
#: rotation NED -> scene (ENU), (w, x, y, z)
Q_SCENE_FROM_NED: Quat = (0.0, _S, _S, 0.0)


def ned_to_scene(north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """A point or vector in NED -> the scene frame (x east, y north, z up)."""
    return (float(east_m), float(north_m), float(-down_m))


def ned_array_to_scene(ned: np.ndarray) -> np.ndarray:
    """(..., 3) NED points -> (..., 3) scene points (float32, what viser sends)."""
    ned = np.asarray(ned, dtype=np.float64)
    out = np.empty(ned.shape, dtype=np.float32)
    out[..., 0] = ned[..., 1]
    out[..., 1] = ned[..., 0]
    out[..., 2] = -ned[..., 2]
    return out


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX Euler angles (NED -> body FRD, aerospace convention) -> quaternion R_ned_body."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def body_attitude_to_scene(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """Attitude of a body given as ZYX Euler NED->body -> the scene quaternion of a node whose children are
    drawn in body FRD coordinates."""
    return quat_mul(Q_SCENE_FROM_NED, quat_from_euler_zyx(roll_rad, pitch_rad, yaw_rad))


def heading_to_scene(heading_rad: float) -> Quat:
    """A heading (NED, 0 = north, clockwise positive) -> scene quaternion of a node drawn in
    forward-starboard-down coordinates (no roll or pitch)."""
    return body_attitude_to_scene(0.0, 0.0, heading_rad)


def rotate(q: Quat, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Rotate vector v by unit quaternion q."""
    w, x, y, z = q
    vq = (0.0, *v)
    qc = (w, -x, -y, -z)
    r = quat_mul(quat_mul(q, vq), qc)
    return (r[1], r[2], r[3])

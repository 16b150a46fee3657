"""Hexacopter 6-DOF rigid body (3DR Hexa, thesis Table 2.1, sec 3.2-3.3, with the digest's fixes).

Frames: position/velocity NED (metres, m/s); attitude ZYX Euler angles (roll phi, pitch theta, yaw psi) NED -> body FRD
(standard rotation R = Rz(psi) Ry(theta) Rx(phi), body -> NED; the thesis's eq 3.2/3.6 have typos, fixed);
body rates p, q, r in body FRD.

Forces (NED): gravity m g down; thrust sum(b Omega_i^2) along -z_body (up); quadratic drag on the **air-relative**
velocity in body axes, opposing it: F_i = -1/2 rho C_d A_i |v_i| v_i with A_x = width*height, A_y = length*height,
A_z = length*width (eq 3.11 with the fix of the digest: air-relative and with the opposing sign). Plus the rotors'
induced (momentum) drag, linear in the air-relative velocity in the rotor plane: F = -k_r v_xy,body (not in the
thesis; every real multirotor has it, and ArduPilot SITL's model has the equivalent: with k_r = 0.82 N s/m the steady
lean angles match the SITL's within ~10 %).

Torques: from the hexa geometry (PLUS layout, rotor 1 forward, then every 60 deg clockwise seen from above, rotors
alternating CW/CCW): tau_x = -sum y_i T_i, tau_y = sum x_i T_i, tau_z = sum s_i d Omega_i^2. The control-allocation
matrix M (4x6, [T, tau_x, tau_y, tau_z] = M [Omega_i^2]) has the structure of eq 3.18; its pseudo-inverse M^+ (eq 3.19)
maps wanted thrust/torques to Omega_i^2, which are then clipped to [0, Omega_max^2] (saturation is physical).
**(fix)** the thesis's printed 3.18 roll row does not sum to zero (a hovering vehicle would roll); the matrix here is
derived from the rotor positions.

Rotational dynamics J w' = tau - w x (J w). Integration: semi-implicit Euler (velocities first, then positions/angles
with the new velocities), stable at dt 0.005-0.02 s with the autopilot's rate loop (which is written for its dt).
Euler angles are integrated from the body rates (eq 3.8 inverted); pitch stays far from +-90 deg (lean limit 45 deg).
"""

from __future__ import annotations

import math

import numpy as np

G = 9.81


def rotation_body_to_ned(roll: float, pitch: float, yaw: float) -> tuple[tuple[float, float, float], ...]:
    """R (body FRD -> NED) for ZYX Euler angles, rows of the matrix."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def allocation_matrix(b: float, d: float, arm_m: float) -> np.ndarray:
    """M (4x6): [T, tau_x, tau_y, tau_z] = M @ Omega^2 for a hexa PLUS frame."""
    m = np.zeros((4, 6))
    for i in range(6):
        a = math.radians(60.0 * i)
        x, y = arm_m * math.cos(a), arm_m * math.sin(a)
        spin = 1.0 if i % 2 == 0 else -1.0  # reaction torque sign (about body z, down)
        m[0, i] = b
        m[1, i] = -y * b
        m[2, i] = x * b
        m[3, i] = spin * d
    return m


class RigidBody:
    """State and physics of the hexacopter. All plain floats for speed."""

    def __init__(self, mass_kg: float = 2.73, arm_m: float = 0.30, inertia: tuple[float, float, float] = (0.035, 0.035, 0.065),
                 drag_coefficient: float = 1.05, frame_lwh_m: tuple[float, float, float] = (0.40, 0.28, 0.18),
                 air_density: float = 1.225, hover_thrust: float = 0.39, rotor_max_radps: float = 1000.0,
                 yaw_torque_ratio_m: float = 0.016, rotor_drag_nspm: float = 0.0, motor_time_constant_s: float = 0.0):
        self.mass = mass_kg
        self.jx, self.jy, self.jz = inertia
        length, width, height = frame_lwh_m
        k = 0.5 * air_density * drag_coefficient
        self.kdx, self.kdy, self.kdz = k * width * height, k * length * height, k * length * width
        self.krotor = rotor_drag_nspm
        self.motor_tc = motor_time_constant_s
        self._alpha_key = -1.0
        self._alpha = 1.0
        self.thrust_max_n = mass_kg * G / hover_thrust
        self.omega_max = rotor_max_radps
        self.b = self.thrust_max_n / 6.0 / rotor_max_radps ** 2
        self.d = self.b * yaw_torque_ratio_m
        m = allocation_matrix(self.b, self.d, arm_m)
        self._m = [list(map(float, row)) for row in m]
        self._minv = [list(map(float, row)) for row in np.linalg.pinv(m)]  # 6x4
        self.w2_max = rotor_max_radps ** 2
        # state
        self.n = self.e = self.d_ = 0.0
        self.vn = self.ve = self.vd = 0.0
        self.roll = self.pitch = self.yaw = 0.0
        self.p = self.q = self.r = 0.0
        # last outputs
        self.thrust_n = 0.0
        self.tau = (0.0, 0.0, 0.0)
        self.omega2 = [0.0] * 6
        self.an = self.ae = self.ad = 0.0  # last NED acceleration (for the land detector / IMU)
        self.drag_ned = (0.0, 0.0, 0.0)

    # -------------------------------------------------------------------------------------------------- mixer
    def allocate(self, thrust_n: float, tx: float, ty: float, tz: float, dt: float = 0.0) -> None:
        """Wanted thrust/torques -> rotor speeds^2 (pseudo-inverse, clipped; first-order motor lag over dt, exact)
        -> actual thrust/torques."""
        wmax = self.w2_max
        if dt != self._alpha_key:
            self._alpha_key = dt
            self._alpha = 1.0 - math.exp(-dt / self.motor_tc) if self.motor_tc > 0.0 and dt > 0.0 else 1.0
        al = self._alpha
        old = self.omega2
        w2 = []
        for i, row in enumerate(self._minv):
            v = row[0] * thrust_n + row[1] * tx + row[2] * ty + row[3] * tz
            v = 0.0 if v < 0.0 else (wmax if v > wmax else v)
            o = old[i]
            w2.append(o + al * (v - o))
        self.omega2 = w2
        w0, w1, w2_, w3, w4, w5 = w2
        self.thrust_n = (w0 + w1 + w2_ + w3 + w4 + w5) * self.b
        r1, r2, r3 = self._m[1], self._m[2], self._m[3]
        self.tau = (
            r1[0] * w0 + r1[1] * w1 + r1[2] * w2_ + r1[3] * w3 + r1[4] * w4 + r1[5] * w5,
            r2[0] * w0 + r2[1] * w1 + r2[2] * w2_ + r2[3] * w3 + r2[4] * w4 + r2[5] * w5,
            r3[0] * w0 + r3[1] * w1 + r3[2] * w2_ + r3[3] * w3 + r3[4] * w4 + r3[5] * w5,
        )

    def drag_force(self, wind_ned: tuple[float, float, float]) -> tuple[float, float, float]:
        """Drag force (NED): quadratic on the frame + rotor drag, on the air-relative velocity, at the current attitude."""
        rm = rotation_body_to_ned(self.roll, self.pitch, self.yaw)
        rn, re, rd = self.vn - wind_ned[0], self.ve - wind_ned[1], self.vd - wind_ned[2]
        # body components = R^T v_rel
        bx = rm[0][0] * rn + rm[1][0] * re + rm[2][0] * rd
        by = rm[0][1] * rn + rm[1][1] * re + rm[2][1] * rd
        bz = rm[0][2] * rn + rm[1][2] * re + rm[2][2] * rd
        fx = -self.kdx * abs(bx) * bx - self.krotor * bx
        fy = -self.kdy * abs(by) * by - self.krotor * by
        fz = -self.kdz * abs(bz) * bz
        return (
            rm[0][0] * fx + rm[0][1] * fy + rm[0][2] * fz,
            rm[1][0] * fx + rm[1][1] * fy + rm[1][2] * fz,
            rm[2][0] * fx + rm[2][1] * fy + rm[2][2] * fz,
        )

    # -------------------------------------------------------------------------------------------------- step
    def step(self, dt: float, wind_ned: tuple[float, float, float]) -> None:
        """Advance by dt with the thrust/torques last set by :meth:`allocate`."""
        cf, sf = math.cos(self.roll), math.sin(self.roll)
        ct, st = math.cos(self.pitch), math.sin(self.pitch)
        cp, sp = math.cos(self.yaw), math.sin(self.yaw)
        # body z axis in NED (third column of R)
        zn, ze, zd = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
        # drag: body axes (columns of R)
        xn, xe, xd = ct * cp, ct * sp, -st
        yn, ye, yd = sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct
        rn, re, rd = self.vn - wind_ned[0], self.ve - wind_ned[1], self.vd - wind_ned[2]
        bx = xn * rn + xe * re + xd * rd
        by = yn * rn + ye * re + yd * rd
        bz = zn * rn + ze * re + zd * rd
        kr = self.krotor
        fx = -self.kdx * abs(bx) * bx - kr * bx
        fy = -self.kdy * abs(by) * by - kr * by
        fz = -self.kdz * abs(bz) * bz
        dn = xn * fx + yn * fy + zn * fz
        de = xe * fx + ye * fy + ze * fz
        dd = xd * fx + yd * fy + zd * fz
        self.drag_ned = (dn, de, dd)
        im = 1.0 / self.mass
        t = self.thrust_n
        self.an = (-t * zn + dn) * im
        self.ae = (-t * ze + de) * im
        self.ad = (-t * zd + dd) * im + G
        self.vn += self.an * dt
        self.ve += self.ae * dt
        self.vd += self.ad * dt
        self.n += self.vn * dt
        self.e += self.ve * dt
        self.d_ += self.vd * dt
        # rotation
        p, q, r = self.p, self.q, self.r
        jx, jy, jz = self.jx, self.jy, self.jz
        tx, ty, tz = self.tau
        self.p = p + dt * (tx - (jz - jy) * q * r) / jx
        self.q = q + dt * (ty - (jx - jz) * r * p) / jy
        self.r = r + dt * (tz - (jy - jx) * p * q) / jz
        p, q, r = self.p, self.q, self.r
        tt = st / ct
        self.roll += dt * (p + (q * sf + r * cf) * tt)
        self.pitch += dt * (q * cf - r * sf)
        self.yaw += dt * (q * sf + r * cf) / ct
        if self.yaw > math.pi:
            self.yaw -= 2.0 * math.pi
        elif self.yaw < -math.pi:
            self.yaw += 2.0 * math.pi

    # -------------------------------------------------------------------------------------------------- helpers
    def euler_rates(self) -> tuple[float, float, float]:
        cf, sf = math.cos(self.roll), math.sin(self.roll)
        ct, st = math.cos(self.pitch), math.sin(self.pitch)
        p, q, r = self.p, self.q, self.r
        return p + (q * sf + r * cf) * st / ct, q * cf - r * sf, (q * sf + r * cf) / ct

    def tilt_rad(self) -> float:
        """Angle between body z and the vertical."""
        return math.acos(max(-1.0, min(1.0, math.cos(self.roll) * math.cos(self.pitch))))

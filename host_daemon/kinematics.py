"""Kinematics of the AeCoM arm on the host: eq. 1-3, 9-13 and the eq. 17-20 config error.

Frames (shared with the simulator, see ``docs/estimation.md``): W world ENU (z up);
V UAV body FLU; B arm base with ``R_V^B = Rx(pi)``, ``t_V^B = [0, 0, -d_base]``, z_B
along the straight backbone (down in hover); E the EE frame (B moved to the tip
when straight); the EE IMU frame is ``S_E = E Rx(pi)``, the base IMU frame is V.
Tendon i sits at ``psi_i = (i-1) pi/2`` in B (T1 +x_B, T2 +y_B, T3 -x_B, T4 -y_B).
Configuration of a tip orientation: ``theta = angle(z_E, z_B)``,
``phi = atan2(z_E . y_B, z_E . x_B)``.

Per-sample functions (attitudes -> configuration, FK, config error) use plain
floats; the 4x4 transforms of eq. 1-2 use numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "arc_length_of",
    "cardan_twist",
    "config_error",
    "config_from_attitudes",
    "config_from_attitudes_no_twist",
    "config_from_tendon_lengths",
    "config_from_tilts",
    "config_of_rotation",
    "ee_pose_world",
    "error_to_tendons",
    "forward_kinematics",
    "homogeneous",
    "inverse_kinematics",
    "no_twist_yaw",
    "quat_about_z",
    "quat_conj",
    "quat_mul",
    "quat_to_rot",
    "rotation_b_e",
    "tendon_changes_from_motor_angles",
    "tendon_length_changes",
    "transform_b_e",
    "transform_v_b",
    "transform_w_v",
]

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
Mat4 = NDArray[np.float64]

N_TENDONS = 4
_SERIES_THETA = 1e-2  # below this |theta| eq. 12 uses its Taylor series


# ============================================================================ quaternions
def quat_mul(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a (x) b`` of [w, x, y, z] quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: Sequence[float]) -> Quat:
    """Conjugate (inverse of a unit quaternion)."""
    w, x, y, z = q
    return (w, -x, -y, -z)


def quat_about_z(angle: float) -> Quat:
    """Rotation by ``angle`` about z."""
    return (math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle))


def quat_to_rot(q: Sequence[float]) -> NDArray[np.float64]:
    """3x3 rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = (float(c) for c in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# ============================================================================ eq. 9-11
def config_of_rotation(rot_b_e: NDArray[np.float64]) -> tuple[float, float]:
    """(theta, phi) of an EE orientation ``R_B^E``: angle of z_E from z_B and its azimuth."""
    zx, zy, zz = float(rot_b_e[0, 2]), float(rot_b_e[1, 2]), float(rot_b_e[2, 2])
    rho = math.hypot(zx, zy)
    return (math.atan2(rho, zz), math.atan2(zy, zx) if rho > 0.0 else 0.0)


def config_from_attitudes(q_base: Sequence[float], q_ee: Sequence[float]) -> tuple[float, float]:
    """eq. 9-11, physically consistent form: (theta, phi) from both IMU quaternions.

    ``q_base`` = ``R_W^V`` (base IMU), ``q_ee`` = ``R_W^{S_E}`` (EE IMU). With
    ``u = R_W^V^T z_{S_E}`` (the EE IMU's z axis in V), ``z_E = -z_{S_E}`` and
    ``R_B^V = Rx(pi)``, ``z_E`` in B is ``(-u_x, u_y, u_z)``. Needs both filters'
    yaws to agree (independent filters drift apart in yaw, see
    ``config_from_attitudes_no_twist``).
    """
    bw, bx, by, bz = q_base
    ew, ex, ey, ez = q_ee
    # z axis of S_E in W: third column of R(q_ee)
    cx = 2.0 * (ex * ez + ew * ey)
    cy = 2.0 * (ey * ez - ew * ex)
    cz = 1.0 - 2.0 * (ex * ex + ey * ey)
    # u = R(q_base)^T c
    ux = (1 - 2 * (by * by + bz * bz)) * cx + 2 * (bx * by + bw * bz) * cy \
        + 2 * (bx * bz - bw * by) * cz
    uy = 2 * (bx * by - bw * bz) * cx + (1 - 2 * (bx * bx + bz * bz)) * cy \
        + 2 * (by * bz + bw * bx) * cz
    uz = 2 * (bx * bz + bw * by) * cx + 2 * (by * bz - bw * bx) * cy \
        + (1 - 2 * (bx * bx + by * by)) * cz
    rho = math.hypot(ux, uy)
    return (math.atan2(rho, uz), math.atan2(uy, -ux) if rho > 0.0 else 0.0)


def no_twist_yaw(
    q_base: Sequence[float], q_ee: Sequence[float], twist: float = 0.0
) -> tuple[float, float]:
    """Yaw ``psi`` (about W's z) that gives ``R_B^E`` the twist ``twist``, and its sensitivity.

    ``q_BE(psi) = q_BV (x) q_WV* (x) Rz(psi) (x) q_WS (x) q_SE = c A + s B`` with
    ``c, s = cos, sin(psi/2)``. The joint shafts forbid twist about the backbone: a
    constant-curvature ``R_B^E`` is a rotation about a horizontal axis of B,
    ``q_BE.z = 0`` (``twist = 0``); a chain of cardan joints twists by a small known
    amount (``cardan_twist``). ``2 atan2(q_z, q_w) = twist`` is linear in (c, s), so
    ``psi = 2 atan2(-C_A, C_B)``, ``C_X = X_z cos(twist/2) - X_w sin(twist/2)``. The
    sensitivity ``hypot(C_A, C_B)`` in [0, 1] is d(twist)/d(psi): 1 when W's vertical
    is along the backbone (``cos(theta/2)`` for a level base), 0 when a yaw turn of
    the EE is a pure bend (e.g. a horizontal straight arm) and the constraint says
    nothing. Apply as ``q_ee <- quat_about_z(psi) (x) q_ee``.
    """
    bw, bx, by, bz = q_base
    # L = q_BV (x) conj(q_WV), q_BV = (0, 1, 0, 0)
    lw, lx, ly, lz = bx, bw, bz, -by
    # R = q_WS (x) q_SE, q_SE = (0, 1, 0, 0)
    ew, ex, ey, ez = q_ee
    rw, rx, ry, rz = -ex, ew, ez, -ey
    # A = L (x) R ;  B = L (x) k (x) R with k (x) R = (-rz, -ry, rx, rw)
    a_z = lw * rz + lx * ry - ly * rx + lz * rw
    a_w = lw * rw - lx * rx - ly * ry - lz * rz
    kw, kx, ky, kz = -rz, -ry, rx, rw
    b_z = lw * kz + lx * ky - ly * kx + lz * kw
    b_w = lw * kw - lx * kx - ly * ky - lz * kz
    if twist != 0.0:
        ct, st = math.cos(0.5 * twist), math.sin(0.5 * twist)
        a_z = a_z * ct - a_w * st
        b_z = b_z * ct - b_w * st
    sens = math.hypot(a_z, b_z)
    if sens == 0.0:
        return (0.0, 0.0)
    psi = 2.0 * math.atan2(-a_z, b_z) if b_z >= 0.0 else 2.0 * math.atan2(a_z, -b_z)
    return (psi, sens)


def _cardan_power(theta_j: float, phi_j: float, n: int) -> Quat:
    """``(Rx(a) Ry(b))^n`` as a quaternion, ``a = -t sin p``, ``b = t cos p`` (t, p per joint)."""
    a = -0.5 * theta_j * math.sin(phi_j)
    b = 0.5 * theta_j * math.cos(phi_j)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    w, vx, vy, vz = ca * cb, sa * cb, ca * sb, sa * sb
    vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    half = n * math.atan2(vn, w)  # half of the total rotation angle
    k = math.sin(half) / vn
    return (math.cos(half), k * vx, k * vy, k * vz)


def cardan_twist(theta: float, phi: float, n_segments: int, iterations: int = 4) -> float:
    """Twist about z of ``n`` equal cardan joints ``Rx(alpha) Ry(beta)`` whose tip has (theta, phi).

    The product of n equal joint rotations is the joint's rotation n times over; its
    swing-twist twist is returned (about ``-sin(2 phi) theta^2 / (4 n)`` for small
    bends). The joint's (alpha, beta) are found by ``iterations`` fixed-point steps so
    that the product's tip really has (theta, phi). A real gimbal chain (and the
    simulator's) twists by this much although no joint twists.
    """
    if n_segments <= 0 or theta == 0.0:
        return 0.0
    n = n_segments
    tj, pj = theta / n, phi
    for _ in range(iterations):
        w, x, y, z = _cardan_power(tj, pj, n)
        zx, zy, zz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
        tj += (theta - math.atan2(math.hypot(zx, zy), zz)) / n
        pj += math.remainder(phi - math.atan2(zy, zx), 2.0 * math.pi)
    w, _, _, z = _cardan_power(tj, pj, n)
    return 2.0 * math.atan2(z, w)


def config_from_attitudes_no_twist(
    q_base: Sequence[float],
    q_ee: Sequence[float],
    min_sensitivity: float = 0.3,
    cardan_segments: int | None = None,
) -> tuple[float, float]:
    """``config_from_attitudes`` after aligning the EE yaw by the no-twist constraint.

    Memoryless: the relative yaw of the two filters is ignored entirely where the
    constraint is informative (``sensitivity >= min_sensitivity``); below it the
    filters' own yaws are used. ``cardan_segments``: expect the twist of that many
    cardan joints (``cardan_twist``, three refinement steps) instead of zero.
    """
    psi, sens = no_twist_yaw(q_base, q_ee)
    if sens < min_sensitivity:
        return config_from_attitudes(q_base, q_ee)
    q = quat_mul(quat_about_z(psi), q_ee)
    th, ph = config_from_attitudes(q_base, q)
    if cardan_segments:
        for _ in range(3):
            psi, sens = no_twist_yaw(q_base, q_ee, cardan_twist(th, ph, cardan_segments))
            q = quat_mul(quat_about_z(psi), q_ee)
            th, ph = config_from_attitudes(q_base, q)
    return (th, ph)


def config_from_tilts(
    roll_base: float, pitch_base: float, roll_ee: float, pitch_ee: float
) -> tuple[float, float]:
    """eq. 9-11 as printed: plane normals from roll and pitch only (yaw never used).

    With ZYX roll ``r`` and pitch ``p`` of each IMU: ``n_r = [cos p, 0, -sin p]`` (the
    pitched x axis), ``n_p = [0, cos r, sin r]`` (the rolled y axis), ``n = n_r x n_p``
    normalised (eq. 10; the paper's ``[c, 0, s]`` has the opposite pitch sign). Then
    ``theta = angle(n_ee, n_b)`` and phi is the angle of the projection of ``z_E`` on
    the base plane from the benchmark ``n_+ = x_B`` (= the base's ``n_r``), measured
    toward ``y_B`` with atan2 (full circle). Exact when each IMU is tilted about one
    axis only; otherwise the assumed zero yaw of the EE costs accuracy (measured in
    ``docs/estimation.md``).
    """
    def normal(r: float, p: float) -> Vec3:
        cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
        nx, ny, nz = sp * cr, -cp * sr, cp * cr
        k = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        return (nx * k, ny * k, nz * k)

    bx, by, bz = normal(roll_base, pitch_base)
    ex, ey, ez = normal(roll_ee, pitch_ee)
    d = ex * bx + ey * by + ez * bz
    cx, cy, cz = ey * bz - ez * by, ez * bx - ex * bz, ex * by - ey * bx
    theta = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), d)
    # projection of n_ee on the base plane (eq. 11); z_E = -n_ee, z_B = -n_b
    px, py, pz = ex - d * bx, ey - d * by, ez - d * bz
    cpb, spb = math.cos(pitch_base), math.sin(pitch_base)
    xvx, xvy, xvz = cpb, 0.0, -spb  # x_B = x_V (n_+)
    yvx, yvy, yvz = by * xvz - bz * xvy, bz * xvx - bx * xvz, bx * xvy - by * xvx  # y_V
    # z_E . x_B = -p . x_V ;  z_E . y_B = (-p) . (-y_V) = p . y_V
    sx = -(px * xvx + py * xvy + pz * xvz)
    sy = px * yvx + py * yvy + pz * yvz
    phi = math.atan2(sy, sx) if (sx != 0.0 or sy != 0.0) else 0.0
    return (theta, phi)


# ============================================================================ eq. 12-13
def _cc_factors(theta: float) -> tuple[float, float]:
    """``(1 - cos t)/t`` and ``sin t / t``, by Taylor series near 0 (smooth at t = 0)."""
    if abs(theta) < _SERIES_THETA:
        t2 = theta * theta
        a = theta * (0.5 - t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 / 40320.0)))
        b = 1.0 - t2 * (1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 / 5040.0))
        return (a, b)
    return ((1.0 - math.cos(theta)) / theta, math.sin(theta) / theta)


def forward_kinematics(theta: float, phi: float, length: float) -> Vec3:
    """eq. 12: tip position in B of a constant-curvature arc of length ``length``.

    ``P = l [(1 - cos t)/t cos phi, (1 - cos t)/t sin phi, sin t / t]``; the division by
    theta is replaced by its series below |theta| = 1e-2, so theta = 0 gives [0, 0, l].
    """
    a, b = _cc_factors(theta)
    return (length * a * math.cos(phi), length * a * math.sin(phi), length * b)


def rotation_b_e(theta: float, phi: float) -> NDArray[np.float64]:
    """``R_B^E`` of a constant-curvature bend: rotation by theta about ``[-sin phi, cos phi, 0]``.

    Its third column is ``z_E = [sin t cos phi, sin t sin phi, cos t]`` (no twist).
    """
    c, s = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(phi), math.sin(phi)
    v = 1.0 - c
    kx, ky = -sp, cp
    return np.array(
        [
            [c + kx * kx * v, kx * ky * v, ky * s],
            [kx * ky * v, c + ky * ky * v, -kx * s],
            [-ky * s, kx * s, c],
        ]
    )


def arc_length_of(p: Sequence[float]) -> float:
    """Arc length of the constant-curvature arc through the origin (tangent z_B) and ``p``.

    ``|P| = l sin(t/2) / (t/2)``, with ``t = 2 atan2(hypot(x, y), z)``.
    """
    x, y, z = (float(c) for c in p)
    r = math.sqrt(x * x + y * y + z * z)
    half = math.atan2(math.hypot(x, y), z)
    if half < 1e-8:
        return r
    return r * half / math.sin(half)


def inverse_kinematics(
    p: Sequence[float],
    length: float | None = None,
    *,
    max_theta: float = math.pi,
    rel_tol: float = 1e-6,
) -> tuple[float, float]:
    """eq. 13: (theta, phi) of a tip position ``p`` in B, with atan2 for phi.

    For a constant-curvature arc ``z/|P| = cos(theta/2)`` exactly, so eq. 13's
    ``2 arccos(|z|/|P|)`` is exact for ``z >= 0``; here ``theta = 2 atan2(hypot(x, y), z)``
    (the same angle, accurate near 0, and correct for ``z < 0``, i.e. theta > pi/2...pi).
    ``phi = atan2(y, x)`` (full circle); on the axis (x = y = 0) theta = 0, phi = 0.

    Raises ValueError for a non-finite ``p``, the origin, ``theta > max_theta``, and,
    when ``length`` is given, a point whose arc length differs from it by more than
    ``rel_tol`` (relative): an inextensible arm of that length cannot reach it.
    """
    x, y, z = (float(c) for c in p)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"tip position must be finite, got {(x, y, z)}")
    rho = math.hypot(x, y)
    if rho == 0.0:
        if z > 0.0:
            theta, phi = 0.0, 0.0
        else:
            raise ValueError(f"tip position {(x, y, z)} is not reachable (theta would be >= 2 pi "
                             "or the arc length 0)")
    else:
        theta = 2.0 * math.atan2(rho, z)
        phi = math.atan2(y, x)
    if theta > max_theta:
        raise ValueError(f"tip position {(x, y, z)} needs theta = {theta:.4f} rad "
                         f"> max_theta = {max_theta:.4f}")
    if length is not None:
        arc = arc_length_of((x, y, z))
        if abs(arc - length) > rel_tol * abs(length):
            raise ValueError(f"tip position {(x, y, z)} is not reachable with arc length "
                             f"{length} m (it lies on an arc of {arc:.6g} m)")
    return (theta, phi)


# ============================================================================ eq. 3
def tendon_length_changes(theta: float, phi: float, r_disk: float) -> tuple[float, ...]:
    """eq. 3: ``delta_l_i = l - l_i = theta r cos(phi - (i-1) pi/2)``, i = 1..4.

    Sign note: the paper prints ``cos(phi + (i-1) mu)``. With T2 at +y_B and phi
    measured from x_B toward y_B (bending toward +y_B shortens T2), the geometry
    gives the minus sign; the two agree for T1/T3 only.
    """
    a = theta * r_disk * math.cos(phi)
    b = theta * r_disk * math.sin(phi)
    return (a, b, -a, -b)


def config_from_tendon_lengths(delta_l: Sequence[float], r_disk: float) -> tuple[float, float]:
    """Inverse of eq. 3 by least squares over the four tendons.

    ``delta_l_i = a cos psi_i + b sin psi_i`` with ``a = theta r cos phi``,
    ``b = theta r sin phi``; the columns are orthogonal, so ``a = (dl1 - dl3)/2``,
    ``b = (dl2 - dl4)/2`` (a common-mode stretch of all four cancels).
    """
    if len(delta_l) != N_TENDONS:
        raise ValueError("need 4 tendon length changes")
    if not r_disk > 0.0:
        raise ValueError("r_disk must be > 0")
    d1, d2, d3, d4 = (float(v) for v in delta_l)
    a = 0.5 * (d1 - d3)
    b = 0.5 * (d2 - d4)
    rho = math.hypot(a, b)
    return (rho / r_disk, math.atan2(b, a) if rho > 0.0 else 0.0)


def tendon_changes_from_motor_angles(
    motor_angles_rad: Sequence[float],
    r_pulley: float,
    zero_angles_rad: Sequence[float] | None = None,
) -> tuple[float, ...]:
    """``delta_l_i = r_pulley (angle_i - zero_i)``; a positive motor angle winds the tendon in.

    ``zero_angles_rad``: the motor angles at the straight configuration (default 0).
    The tendons' elastic stretch is ignored: that is the conventional model's weakness.
    """
    if len(motor_angles_rad) != N_TENDONS:
        raise ValueError("need 4 motor angles")
    z = (0.0,) * N_TENDONS if zero_angles_rad is None else tuple(zero_angles_rad)
    return tuple(r_pulley * (float(a) - float(b)) for a, b in zip(motor_angles_rad, z,
                                                                  strict=True))


# ============================================================================ eq. 1-2
def homogeneous(rot: NDArray[np.float64], t: Sequence[float]) -> Mat4:
    """eq. 2: ``[[R, t], [0, 1]]``."""
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = np.asarray(t, dtype=float)
    return out


def transform_w_v(uav_pos_w: Sequence[float], uav_quat_w: Sequence[float]) -> Mat4:
    """``T_W^V`` from the UAV position and attitude (VICON/VIO)."""
    return homogeneous(quat_to_rot(uav_quat_w), uav_pos_w)


def transform_v_b(d_base: float) -> Mat4:
    """``T_V^B``: ``R = Rx(pi)`` (z_B down along the backbone), ``t = [0, 0, -d_base]``.

    The paper's ``R_V^B = I`` holds for its axis naming; with z_B along the backbone
    and V = FLU the mounting rotation is Rx(pi).
    """
    return homogeneous(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, -d_base))


def transform_b_e(theta: float, phi: float, length: float) -> Mat4:
    """``T_B^E`` of a constant-curvature bend (eq. 12 and ``rotation_b_e``)."""
    return homogeneous(rotation_b_e(theta, phi), forward_kinematics(theta, phi, length))


def ee_pose_world(
    uav_pos_w: Sequence[float],
    uav_quat_w: Sequence[float],
    d_base: float,
    theta: float,
    phi: float,
    length: float,
) -> Mat4:
    """eq. 1: ``T_W^E = T_W^V T_V^B T_B^E`` (4x4)."""
    out: Mat4 = (
        transform_w_v(uav_pos_w, uav_quat_w)
        @ transform_v_b(d_base)
        @ transform_b_e(theta, phi, length)
    )
    return out


# ============================================================================ eq. 17-20
def config_error(theta: float, phi: float, theta_d: float, phi_d: float) -> tuple[float, float]:
    """eq. 17-19 in the physically consistent form: ``e = v_d - v`` in the base plane.

    ``v = [sin t cos phi, sin t sin phi]`` is the projection of the unit EE normal
    ``z_E`` on B's x-y plane: its length is ``sin theta`` (the paper prints
    ``cos theta``, which is the normal's component along z_B, and swaps the axes:
    its ``[c s(phi), c c(phi)]`` lists the T2/T4 axis first). Here ``e_x`` lies on
    x_B (the T1/T3 axis) and ``e_y`` on y_B (T2/T4).
    """
    st, std = math.sin(theta), math.sin(theta_d)
    return (std * math.cos(phi_d) - st * math.cos(phi), std * math.sin(phi_d) - st * math.sin(phi))


def config_error_rotation(theta: float, phi: float, theta_d: float,
                          phi_d: float) -> tuple[float, float]:
    """The same error with the tilt's rotation vector ``v = theta [cos phi, sin phi]``.

    ``config_error``'s projection ``sin theta`` stops growing at theta = 90 deg and falls
    beyond it, so a loop on it loses its gain near 90 deg and, past it, pushes the wrong way
    (the arm runs away to its joint stops on a 90 deg swing). The rotation vector agrees with
    the projection to first order (sin theta ~ theta), is monotonic in theta over the whole
    range, and keeps the same axes and signs, so `error_to_tendons` applies unchanged. The
    controllers use it by default (`[loop] error_form` in the daemon's config).
    """
    return (theta_d * math.cos(phi_d) - theta * math.cos(phi),
            theta_d * math.sin(phi_d) - theta * math.sin(phi))


ERROR_FORMS = {"projection": config_error, "rotation": config_error_rotation}


def error_to_tendons(e_x: float, e_y: float) -> tuple[float, float, float, float]:
    """eq. 20 with our geometry: ``E = [e_x, e_y, -e_x, -e_y]`` (T1..T4).

    From eq. 3, ``delta_l_i ~ r (v_x cos psi_i + v_y sin psi_i)``, so a change ``e`` of
    the config vector asks tendon i to shorten by ``e . [cos psi_i, sin psi_i]``: T1
    (+x_B) pulls more and T3 less for ``e_x > 0``, T2 (+y_B) more and T4 less for
    ``e_y > 0``. The paper's ``[e_y, -e_x, -e_y, e_x]`` is the same law in its axis
    naming (e_y on T1/T3, e_x on T2/T4 with T2 on the negative side).
    """
    return (e_x, e_y, -e_x, -e_y)

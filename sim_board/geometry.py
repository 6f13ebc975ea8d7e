"""Geometry of the pseudo-rigid-body arm: kinematics, tendon paths, mass matrix, gravity.

Everything is expressed in the arm base frame B (z_B along the straight backbone
from the base to the tip). The arm is a chain of ``n`` gimbal joints. Joint k
(k = 0..n-1) has the generalised coordinates ``q[2k] = alpha_k`` and
``q[2k+1] = beta_k`` and the no-twist rotation ``Q_k = Rx(alpha_k) @ Ry(beta_k)``,
so ``beta > 0`` tilts the backbone toward +x_B (tendon T1, phi = 0) and
``alpha < 0`` tilts it toward +y_B (tendon T2, phi = +90 deg).

Joint centres sit in the middle of each segment (the usual PRB placement that
reproduces a constant-curvature arc well): joint 0 is ``l_seg/2`` from the base
disk, consecutive joints are ``l_seg`` apart, the tip (EE disk, origin of E) is
``l_seg/2`` beyond the last joint. Body k is the rigid piece between joint k and
joint k+1 (the last body is half a segment long).

Tendon i (i = 0..3, T1..T4) runs through holes at radius ``r`` and angle
``i*pi/2``. Across joint k it runs straight from the hole on the disk ``gap/2``
before the joint centre to the hole on the disk ``gap/2`` after it; along the
rigid bodies its length does not change. Hence the exact 3-D path length is

    L_i(q) = l - n*gap + sum_k | Q_k a_i - b_i |,  a_i = (r c_i, r s_i, +gap/2),
                                                   b_i = (r c_i, r s_i, -gap/2),

which reduces to eq. 3 to first order for a constant-curvature bend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_board.plant_params import PlantParams

FloatArray = NDArray[np.float64]

N_TENDONS = 4


@dataclass
class Kinematics:
    """Forward kinematics of one configuration (all in B)."""

    rot: FloatArray  # (n+1, 3, 3): rot[0] = I (B), rot[k+1] = orientation of body k
    joint_pos: FloatArray  # (n, 3) joint centres
    axes: FloatArray  # (2n, 3) unit rotation axes, in kinematic order
    axis_origin: FloatArray  # (2n, 3) a point on each axis (the joint centre)
    body_com: FloatArray  # (n, 3)
    tip_pos: FloatArray  # (3,) origin of E (EE disk)
    payload_pos: FloatArray  # (3,) payload centre of mass


@dataclass
class TendonGeometry:
    """Tendon path lengths and their first and second derivatives."""

    length_m: FloatArray  # (4,)
    jacobian: FloatArray  # (4, 2n)  dL/dq
    hessian_blocks: FloatArray  # (4, n, 2, 2)  d2L/dq_k2 (L is separable per joint)


def rot_x(angle: float) -> FloatArray:
    """Rotation about x."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation about y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_to_rot(q_wxyz: FloatArray | tuple[float, ...] | list[float]) -> FloatArray:
    """Rotation matrix of a unit quaternion [w, x, y, z] (normalised first)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_quat(rot: FloatArray) -> FloatArray:
    """Unit quaternion [w, x, y, z] (w >= 0) of a rotation matrix (Shepperd's method)."""
    m = rot
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q, dtype=np.float64)
    if out[0] < 0.0:
        out = -out
    return out / float(np.linalg.norm(out))


def configuration_of(rot_b_e: FloatArray) -> tuple[float, float]:
    """(theta, phi) of an EE orientation: theta = angle(z_E, z_B), phi = atan2(z_E.y_B, z_E.x_B)."""
    zx, zy, zz = float(rot_b_e[0, 2]), float(rot_b_e[1, 2]), float(rot_b_e[2, 2])
    theta = math.atan2(math.hypot(zx, zy), zz)
    phi = math.atan2(zy, zx) if theta > 1e-12 else 0.0
    return theta, phi


def joint_bend_angles(q: FloatArray) -> FloatArray:
    """Bending angle of every gimbal: angle between the z axes before and after it."""
    bend: FloatArray = np.arccos(np.clip(np.cos(q[0::2]) * np.cos(q[1::2]), -1.0, 1.0))
    return bend


class ArmModel:
    """Constant data of the chain (masses, inertias, tendon holes) and its geometry maps."""

    def __init__(self, params: PlantParams, payload_kg: float | None = None) -> None:
        p = params
        n = p.n_segments
        self.params = p
        self.n = n
        self.ndof = 2 * n
        self.seg_len = p.segment_length_m
        self.r = p.disk_radius_m
        self.h = 0.5 * p.joint_gap_m
        m_seg = p.arm_mass_kg / n
        # Body k spans joint k -> joint k+1 (last: joint n-1 -> tip, half a segment).
        lengths = np.full(n, self.seg_len)
        lengths[-1] = 0.5 * self.seg_len
        self.body_mass = m_seg * lengths / self.seg_len
        self.body_com_offset = 0.5 * lengths
        self.inertia_transverse = self.body_mass * (lengths**2 / 12.0 + self.r**2 / 4.0)
        self.inertia_axial = self.body_mass * self.r**2 / 2.0
        self.axis_joint = np.repeat(np.arange(n), 2)
        # mask[a, k]: axis a moves body k (axis a belongs to a joint at or before body k)
        self.axis_body_mask = (self.axis_joint[:, None] <= np.arange(n)[None, :]).astype(float)
        angles = np.arange(N_TENDONS) * (math.pi / 2.0)
        self.hole_x = (self.r * np.cos(angles))[:, None]
        self.hole_y = (self.r * np.sin(angles))[:, None]
        self.payload_kg = p.payload_kg if payload_kg is None else payload_kg
        self._upper = np.triu(np.ones((self.ndof, self.ndof), dtype=bool))
        self._d2_const = 2.0 * (self.r**2 + self.h**2)
        self._l_const = p.arm_length_m - n * 2.0 * self.h
        self._coef = self._tendon_coefficients()

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, q: FloatArray) -> Kinematics:
        """Forward kinematics (frames, joint axes, mass points) of configuration q.

        Scalar Python for the 5-joint recursion (cheaper than numpy on 3x3 blocks).
        """
        n = self.n
        seg = self.seg_len
        ql = q.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        rots = [(r00, r01, r02, r10, r11, r12, r20, r21, r22)]
        axes: list[tuple[float, float, float]] = []
        joints: list[tuple[float, float, float]] = []
        zs: list[tuple[float, float, float]] = []
        px, py, pz = 0.0, 0.0, 0.5 * seg
        cos, sin = math.cos, math.sin
        for k in range(n):
            a, b = ql[2 * k], ql[2 * k + 1]
            ca, sa, cb, sb = cos(a), sin(a), cos(b), sin(b)
            axes.append((r00, r10, r20))
            axes.append((r01 * ca + r02 * sa, r11 * ca + r12 * sa, r21 * ca + r22 * sa))
            # R <- R @ Q, Q = [[cb, 0, sb], [sa sb, ca, -sa cb], [-ca sb, sa, ca cb]]
            q10, q12, q20, q22 = sa * sb, -sa * cb, -ca * sb, ca * cb
            r00, r01, r02 = (r00 * cb + r01 * q10 + r02 * q20, r01 * ca + r02 * sa,
                             r00 * sb + r01 * q12 + r02 * q22)
            r10, r11, r12 = (r10 * cb + r11 * q10 + r12 * q20, r11 * ca + r12 * sa,
                             r10 * sb + r11 * q12 + r12 * q22)
            r20, r21, r22 = (r20 * cb + r21 * q10 + r22 * q20, r21 * ca + r22 * sa,
                             r20 * sb + r21 * q12 + r22 * q22)
            rots.append((r00, r01, r02, r10, r11, r12, r20, r21, r22))
            joints.append((px, py, pz))
            zs.append((r02, r12, r22))
            if k < n - 1:
                px, py, pz = px + seg * r02, py + seg * r12, pz + seg * r22
        h = 0.5 * seg
        tip = np.array([px + h * r02, py + h * r12, pz + h * r22])
        joint_pos = np.array(joints)
        z = np.array(zs)
        off = self.params.payload_com_offset_m
        return Kinematics(
            rot=np.array(rots).reshape(n + 1, 3, 3),
            joint_pos=joint_pos,
            axes=np.array(axes),
            axis_origin=np.repeat(joint_pos, 2, axis=0),
            body_com=joint_pos + self.body_com_offset[:, None] * z,
            tip_pos=tip,
            payload_pos=tip + off * z[-1],
        )

    def kinematics_numpy(self, q: FloatArray) -> Kinematics:
        """Reference implementation of ``kinematics`` with numpy matrix products (tests)."""
        n = self.n
        ca, sa = np.cos(q[0::2]), np.sin(q[0::2])
        cb, sb = np.cos(q[1::2]), np.sin(q[1::2])
        rot = np.empty((n + 1, 3, 3))
        rot[0] = np.eye(3)
        for k in range(n):
            rot[k + 1] = rot[k] @ (rot_x(float(q[2 * k])) @ rot_y(float(q[2 * k + 1])))
        prox = rot[:-1]
        axes = np.empty((2 * n, 3))
        axes[0::2] = prox[:, :, 0]
        axes[1::2] = prox[:, :, 1] * ca[:, None] + prox[:, :, 2] * sa[:, None]
        del cb, sb
        z = rot[1:, :, 2]
        joint_pos = np.empty((n, 3))
        joint_pos[0] = (0.0, 0.0, 0.5 * self.seg_len)
        if n > 1:
            joint_pos[1:] = joint_pos[0] + self.seg_len * np.cumsum(z[:-1], axis=0)
        tip = joint_pos[-1] + 0.5 * self.seg_len * z[-1]
        return Kinematics(
            rot=rot,
            joint_pos=joint_pos,
            axes=axes,
            axis_origin=np.repeat(joint_pos, 2, axis=0),
            body_com=joint_pos + self.body_com_offset[:, None] * z,
            tip_pos=tip,
            payload_pos=tip + self.params.payload_com_offset_m * z[-1],
        )

    def point_jacobians(
        self, kin: Kinematics, points: FloatArray, bodies: NDArray[np.int64]
    ) -> FloatArray:
        """Translational Jacobians, shape (2n, 3, npts), of points attached to ``bodies``.

        Column a of point p is w_a x (p_p - o_a) if axis a moves body(p), else 0;
        computed for all pairs with one mat-mul of the stacked skew matrices.
        """
        w = kin.axes
        nax = w.shape[0]
        sk = np.zeros((nax, 3, 3))
        sk[:, 0, 1] = -w[:, 2]
        sk[:, 0, 2] = w[:, 1]
        sk[:, 1, 0] = w[:, 2]
        sk[:, 1, 2] = -w[:, 0]
        sk[:, 2, 0] = -w[:, 1]
        sk[:, 2, 1] = w[:, 0]
        wp = (sk.reshape(3 * nax, 3) @ points.T).reshape(nax, 3, -1)
        wo = np.einsum("aij,aj->ai", sk, kin.axis_origin)
        mask = self.axis_body_mask[:, bodies]  # (2n, npts)
        out: FloatArray = (wp - wo[:, :, None]) * mask[:, None, :]
        return out

    def mass_points(self, kin: Kinematics) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Point masses (positions, masses, bodies): body centres of mass and the payload."""
        pts = np.vstack([kin.body_com, kin.payload_pos[None, :]])
        masses = np.append(self.body_mass, self.payload_kg)
        bodies = np.append(np.arange(self.n), self.n - 1)
        return pts, masses, bodies

    def mass_matrix(self, kin: Kinematics, jac: FloatArray, masses: FloatArray) -> FloatArray:
        """M(q) = sum_j m_j Jv_j^T Jv_j + sum_k Jw_k^T I_k Jw_k (point masses + slender bodies)."""
        flat = (jac * np.sqrt(masses)[None, None, :]).reshape(self.ndof, -1)
        m_trans = flat @ flat.T
        w = kin.axes
        z = kin.rot[1:, :, 2]
        mask = self.axis_body_mask
        m_rot = (w @ w.T) * ((mask * self.inertia_transverse[None, :]) @ mask.T)
        ma = mask * (w @ z.T)
        m_rot += (ma * (self.inertia_axial - self.inertia_transverse)[None, :]) @ ma.T
        out: FloatArray = m_trans + m_rot
        return out

    def gravity_maps(
        self, kin: Kinematics, jac: FloatArray, points: FloatArray, masses: FloatArray,
        g_b: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Gravity map P (tau_g = P @ g_B), its Hessian dtau_g/dq at g_B, Euler map E.

        tau_g,a = sum_j m_j g . (w_a x (p_j - o_a)) = g . P_a with P_a = w_a x S_a,
        S_a = sum_{j distal of a} m_j (p_j - o_a); for a <= b (a proximal)
        dtau_a/dq_b = g . (w_a x (w_b x S_b)) = (g x w_a) . P_b.
        E maps the base angular acceleration dw to the Euler-force torque
        tau = sum_j m_j Jv_j^T (p_j x dw), i.e. E_a = sum_j m_j (Jv_j,a x p_j).
        """
        pmap: FloatArray = jac @ masses  # (2n, 3)
        w = kin.axes
        gx, gy, gz = float(g_b[0]), float(g_b[1]), float(g_b[2])
        gw = np.empty_like(w)
        gw[:, 0] = gy * w[:, 2] - gz * w[:, 1]
        gw[:, 1] = gz * w[:, 0] - gx * w[:, 2]
        gw[:, 2] = gx * w[:, 1] - gy * w[:, 0]
        hu = gw @ pmap.T
        hess = np.where(self._upper, hu, hu.T)
        mp = points * masses[:, None]
        emap = np.empty_like(pmap)
        emap[:, 0] = jac[:, 1, :] @ mp[:, 2] - jac[:, 2, :] @ mp[:, 1]
        emap[:, 1] = jac[:, 2, :] @ mp[:, 0] - jac[:, 0, :] @ mp[:, 2]
        emap[:, 2] = jac[:, 0, :] @ mp[:, 1] - jac[:, 1, :] @ mp[:, 0]
        return pmap, hess, emap

    # ------------------------------------------------------------------ tendons
    def _b_values(self, ca: FloatArray, sa: FloatArray, cb: FloatArray, sb: FloatArray
                  ) -> FloatArray:
        """B = b_i . (Q a_i) and its first/second derivatives, shape (6, 4, m).

        Rows: B, B_a, B_b, B_aa, B_bb, B_ab. With the holes at (+-r, 0) (T1, T3) and
        (0, +-r) (T2, T4) each splits into a part common to the pair and a part that
        flips sign within it.
        """
        r, h = self.r, self.h
        rr, hh, rh = r * r, h * h, r * h
        cc, ss, sc, cs = ca * cb, sa * sb, sa * cb, ca * sb
        pa, pb = 1.0 + ca, 1.0 + cb
        even = np.array([
            [rr * cb - hh * cc, rr * ca - hh * cc],
            [hh * sc, (hh * cb - rr) * sa],
            [(hh * ca - rr) * sb, hh * cs],
            [hh * cc, hh * cc - rr * ca],
            [hh * cc - rr * cb, hh * cc],
            [-hh * ss, -hh * ss],
        ])
        odd = rh * np.array([
            [sb * pa, -sa * pb],
            [-ss, -ca * pb],
            [cb * pa, ss],
            [-cs, sa * pb],
            [-sb * pa, sc],
            [-sc, cs],
        ])
        out: FloatArray = np.concatenate([even + odd, even - odd], axis=1)  # T1, T2, T3, T4
        return out

    def _tendon_coefficients(self) -> FloatArray:
        """(24, 8) matrix C with B-values = C @ [ca, cb, sa, sb, ca cb, sa sb, sa cb, ca sb]."""
        ang = np.random.default_rng(0).uniform(-1.0, 1.0, (2, 40))
        ca, sa, cb, sb = np.cos(ang[0]), np.sin(ang[0]), np.cos(ang[1]), np.sin(ang[1])
        terms = np.array([ca, cb, sa, sb, ca * cb, sa * sb, sa * cb, ca * sb])
        vals = self._b_values(ca, sa, cb, sb).reshape(24, -1)
        coef, *_ = np.linalg.lstsq(terms.T, vals.T, rcond=None)
        out: FloatArray = coef.T
        return out

    def tendons(self, q: FloatArray) -> TendonGeometry:
        """Exact 3-D tendon path lengths, Jacobian dL/dq and per-joint Hessian blocks.

        d_ik = sqrt(2 (r^2 + h^2) - 2 B), B = b_i . (Q_k a_i); B and its derivatives are
        linear in 8 trigonometric products of (alpha_k, beta_k), evaluated as one mat-mul.
        """
        ca, sa = np.cos(q[0::2]), np.sin(q[0::2])
        cb, sb = np.cos(q[1::2]), np.sin(q[1::2])
        terms = np.array([ca, cb, sa, sb, ca * cb, sa * sb, sa * cb, ca * sb])
        f = (self._coef @ terms).reshape(6, N_TENDONS, self.n)
        d = np.sqrt(np.maximum(self._d2_const - 2.0 * f[0], 1e-12))
        inv_d = 1.0 / d
        da = -f[1] * inv_d
        db = -f[2] * inv_d
        hess = np.empty((N_TENDONS, self.n, 2, 2))
        hess[:, :, 0, 0] = -(f[3] + da * da) * inv_d
        hess[:, :, 1, 1] = -(f[4] + db * db) * inv_d
        hab = -(f[5] + da * db) * inv_d
        hess[:, :, 0, 1] = hab
        hess[:, :, 1, 0] = hab
        jac = np.empty((N_TENDONS, self.ndof))
        jac[:, 0::2] = da
        jac[:, 1::2] = db
        length = self._l_const + d.sum(axis=1)
        return TendonGeometry(length_m=length, jacobian=jac, hessian_blocks=hess)

    def tendons_general(self, q: FloatArray) -> TendonGeometry:
        """Same as ``tendons`` from the general hole formula (any hole angle; for tests)."""
        ca, sa = np.cos(q[0::2])[None, :], np.sin(q[0::2])[None, :]
        cb, sb = np.cos(q[1::2])[None, :], np.sin(q[1::2])[None, :]
        x, y, h = self.hole_x, self.hole_y, self.h
        xx, yy, xy, hh, xh, yh = x * x, y * y, x * y, h * h, x * h, y * h
        b0 = (
            xx * cb + xh * sb + xy * sa * sb + yy * ca - yh * sa * cb + xh * ca * sb
            - yh * sa - hh * ca * cb
        )
        ba = xy * ca * sb - yy * sa - yh * ca * cb - xh * sa * sb - yh * ca + hh * sa * cb
        bb = -xx * sb + xh * cb + xy * sa * cb + yh * sa * sb + xh * ca * cb + hh * ca * sb
        baa = -xy * sa * sb - yy * ca + yh * sa * cb - xh * ca * sb + yh * sa + hh * ca * cb
        bbb = -xx * cb - xh * sb - xy * sa * sb + yh * sa * cb - xh * ca * sb + hh * ca * cb
        bab = xy * ca * cb + yh * ca * sb - xh * sa * cb - hh * sa * sb
        d2 = np.maximum(2.0 * (self.r**2 + hh) - 2.0 * b0, 1e-12)
        d = np.sqrt(d2)
        da = -ba / d
        db = -bb / d
        d3 = d2 * d
        hess = np.empty((N_TENDONS, self.n, 2, 2))
        hess[:, :, 0, 0] = -baa / d - ba * ba / d3
        hess[:, :, 1, 1] = -bbb / d - bb * bb / d3
        hess[:, :, 0, 1] = -bab / d - ba * bb / d3
        hess[:, :, 1, 0] = hess[:, :, 0, 1]
        jac = np.empty((N_TENDONS, self.ndof))
        jac[:, 0::2] = da
        jac[:, 1::2] = db
        length = self.params.arm_length_m - self.n * 2.0 * h + d.sum(axis=1)
        return TendonGeometry(length_m=length, jacobian=jac, hessian_blocks=hess)

    def straight_tendon_length_m(self) -> float:
        """Path length of every tendon when the arm is straight (= arm length l)."""
        return self.params.arm_length_m

    def joint_wraps(self, q: FloatArray) -> list[float]:
        """Wrap angle of a tendon from the base disk to the holes of gimbal k (rad):
        the bends of the proximal gimbals plus half of this one's (each hole turns the
        tendon by about half the bend of the adjacent gimbal)."""
        ql = q.tolist()
        wrap = 0.0
        out = []
        for k in range(self.n):
            c = math.cos(ql[2 * k]) * math.cos(ql[2 * k + 1])
            th = math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
            out.append(wrap + 0.5 * th)
            wrap += th
        return out

    def friction_attenuation(self, q: FloatArray) -> FloatArray:
        """Capstan factor per joint: tension at joint k / tension at the motor (lumped model).

        exp(-mu * (base wrap + sum of bends of proximal joints + half of this joint's bend)).
        """
        mu = self.params.friction_coefficient
        wrap = self.params.base_routing_wrap_rad
        return np.array([math.exp(-mu * (wrap + w)) for w in self.joint_wraps(q)])

    # ------------------------------------------------------------------ joint stop
    def joint_limit(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Torque and stiffness (-Hessian) of the hardening disk-contact stop.

        U = 1/2 k_lim (|q_k| - theta_max)^2 for |q_k| = sqrt(alpha_k^2 + beta_k^2) > theta_max.
        """
        p = self.params
        tau = np.zeros(self.ndof)
        stiff = np.zeros((self.ndof, self.ndof))
        qa = q[0::2]
        qb = q[1::2]
        mag = np.hypot(qa, qb)
        for k in np.nonzero(mag > p.joint_limit_rad)[0]:
            m = float(mag[k])
            u = np.array([qa[k], qb[k]]) / m
            pen = m - p.joint_limit_rad
            kl = p.joint_limit_stiffness_nm_per_rad
            sl = slice(2 * k, 2 * k + 2)
            tau[sl] = -kl * pen * u
            uu = np.outer(u, u)
            stiff[sl, sl] = kl * (uu + (pen / m) * (np.eye(2) - uu))
        return tau, stiff

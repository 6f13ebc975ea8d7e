/* The flying base's per-step hot path in C (sim_board/base_c.py loads it through ctypes):
 * Quadrotor.step (rotor lag, forces, rigid body), GeometricController.update (eq. 14-16 with
 * the allocation), Quadrotor.base_state and arm_mass_of_model + Quadrotor.set_arm, each the
 * Python reference's IEEE double operations in the Python's order (sim_board/quadrotor.py,
 * sim_board/flight_controller.py), so every state float is the same bits.
 *
 * Built with -O2 -ffp-contract=off -fno-fast-math -fno-builtin (no FMA contraction, no
 * reassociation, every math function the libm call CPython's math module makes). The one
 * exception is math.hypot, which CPython computes itself: it is called here, through the C API,
 * as the same function object (the library is loaded with ctypes.PyDLL: the GIL is held).
 *
 * The state is one struct of doubles (FB_FIELDS); Python reads it through a memoryview and
 * checks the layout against fb_field_names at load. A step returns 0, or FB_EDOM / FB_EDIV where
 * the Python raises ValueError("math domain error") / ZeroDivisionError, with the state stored
 * up to that point as the Python leaves it. */
#include <math.h>
#include <stddef.h>

#define FB_EDOM 1
#define FB_EDIV 2
#define FB_EPY 3

#define FB_FIELDS(X) \
    X(kf) X(km_kf) X(arm_a) X(wmax) X(wmin) X(g) X(alpha) X(h) X(fc_dt) \
    X(mass) X(cx) X(cy) X(cz) X(j00) X(j01) X(j02) X(j11) X(j12) X(j22) \
    X(i00) X(i01) X(i02) X(i11) X(i12) X(i22) X(tipx) X(tipy) X(tipz) \
    X(rw0) X(rw1) X(rw2) X(rw3) X(rc0) X(rc1) X(rc2) X(rc3) X(t0) X(t1) X(t2) X(t3) \
    X(qw) X(qx) X(qy) X(qz) X(wx) X(wy) X(wz) X(dwx) X(dwy) X(dwz) \
    X(vx) X(vy) X(vz) X(ax) X(ay) X(az) X(px) X(py) X(pz) X(time_s) X(fex) X(fey) X(fez) \
    X(kp0) X(kp1) X(kp2) X(kv0) X(kv1) X(kv2) X(ki0) X(ki1) X(ki2) \
    X(kr0) X(kr1) X(kr2) X(kw0) X(kw1) X(kw2) X(kj0) X(kj1) X(kj2) \
    X(ff) X(int_within) X(tlo) X(thi) X(ilim0) X(ilim1) X(ilim2) X(irlim0) X(irlim1) X(irlim2) X(tan_tilt) \
    X(fj00) X(fj01) X(fj02) X(fj10) X(fj11) X(fj12) X(fj20) X(fj21) X(fj22) \
    X(fsx) X(fsy) X(fsz) \
    X(ix0) X(ix1) X(ix2) X(ir0) X(ir1) X(ir2) X(fc_yaw) X(fc_cy) X(fc_sy) \
    X(fthrust) X(fm0) X(fm1) X(fm2) X(er0) X(er1) X(er2) X(ex0) X(ex1) X(ex2) \
    X(spp0) X(spp1) X(spp2) X(spv0) X(spv1) X(spv2) X(spa0) X(spa1) X(spa2) X(spyaw) \
    X(bq0) X(bq1) X(bq2) X(bq3) X(bw0) X(bw1) X(bw2) X(bd0) X(bd1) X(bd2) \
    X(ba0) X(ba1) X(ba2) X(bp0) X(bp1) X(bp2) \
    X(am_mt) X(am_sx) X(am_sy) X(am_sz) X(am_ixx) X(am_ixy) X(am_ixz) X(am_iyy) X(am_iyz) \
    X(am_izz) X(am_tx) X(am_ty) X(am_tz)

#define FB_DECL(n) double n;
#define FB_NAME(n) #n " "

typedef struct { FB_FIELDS(FB_DECL) } fb_state;

const char fb_field_names[] = FB_FIELDS(FB_NAME);
const size_t fb_state_size = sizeof(fb_state);

/* CPython's math.hypot (the stable ABI's calls; the library is loaded into the interpreter) */
typedef struct _object PyObject;
extern PyObject *PyFloat_FromDouble(double v);
extern double PyFloat_AsDouble(PyObject *o);
extern PyObject *PyObject_CallFunctionObjArgs(PyObject *callable, ...);
extern void Py_DecRef(PyObject *o);
extern PyObject *PyErr_Occurred(void);

static PyObject *py_hypot;

/* math.hypot, the object the Python calls (0 once it is set; FB_EPY without it) */
int fb_set_hypot(PyObject *fn) {
    py_hypot = fn;
    return fn == NULL;
}

static int call_hypot(double a, double b, double *out) {
    PyObject *x, *y, *r;
    if (py_hypot == NULL) return FB_EPY;
    x = PyFloat_FromDouble(a);
    y = PyFloat_FromDouble(b);
    r = (x && y) ? PyObject_CallFunctionObjArgs(py_hypot, x, y, NULL) : NULL;
    if (x) Py_DecRef(x);
    if (y) Py_DecRef(y);
    if (r == NULL) return FB_EPY;
    *out = PyFloat_AsDouble(r);
    Py_DecRef(r);
    return (*out == -1.0 && PyErr_Occurred()) ? FB_EPY : 0;
}

/* math.sin / math.cos: ValueError for an infinite argument (a NaN passes through) */
#define DOM(x) do { if (isinf(x)) return FB_EDOM; } while (0)
#define DIV(x) do { if ((x) == 0.0) return FB_EDIV; } while (0)

/* Quadrotor.rot: quat_to_rot(q), rows */
static void quat_rot(const fb_state *s, double r[9]) {
    double w = s->qw, x = s->qx, y = s->qy, z = s->qz;
    r[0] = 1 - 2 * (y * y + z * z);
    r[1] = 2 * (x * y - w * z);
    r[2] = 2 * (x * z + w * y);
    r[3] = 2 * (x * y + w * z);
    r[4] = 1 - 2 * (x * x + z * z);
    r[5] = 2 * (y * z - w * x);
    r[6] = 2 * (x * z - w * y);
    r[7] = 2 * (y * z + w * x);
    r[8] = 1 - 2 * (x * x + y * y);
}

static double clampw(double c, double wmax, double wmin) {
    return c > wmax ? wmax : (c < wmin ? wmin : c);
}

/* Quadrotor.step(h): alpha is the Python's (1 - exp(-h/tau), set when h changes) */
/* Euler's equation, dw/dt = J^-1 (M - w x J w) (Quadrotor._wdot, the same operations in the
 * same order) */
static void wdot(const fb_state *s, double wx, double wy, double wz, double mx, double my,
                 double mz, double *d0, double *d1, double *d2) {
    double hx = s->j00 * wx + s->j01 * wy + s->j02 * wz;
    double hy = s->j01 * wx + s->j11 * wy + s->j12 * wz;
    double hz = s->j02 * wx + s->j12 * wy + s->j22 * wz;
    double ex = mx - (wy * hz - wz * hy);
    double ey = my - (wz * hx - wx * hz);
    double ez = mz - (wx * hy - wy * hx);
    *d0 = s->i00 * ex + s->i01 * ey + s->i02 * ez;
    *d1 = s->i01 * ex + s->i11 * ey + s->i12 * ez;
    *d2 = s->i02 * ex + s->i12 * ey + s->i22 * ez;
}

int fb_quad_step(fb_state *s) {
    double h = s->h, al = s->alpha, kf = s->kf, wmax = s->wmax, wmin = s->wmin;
    double c1 = clampw(s->rc0, wmax, wmin), c2 = clampw(s->rc1, wmax, wmin);
    double c3 = clampw(s->rc2, wmax, wmin), c4 = clampw(s->rc3, wmax, wmin);
    double w1 = s->rw0, w2 = s->rw1, w3 = s->rw2, w4 = s->rw3;
    double t1, t2, t3, t4, a, ft, cx, cy, cz, mx, my, mz, fe0, fe1, fe2;
    double wx, wy, wz, hh, d0, d1, d2, ox, oy, oz, n;
    double w, x, y, z, r02, r12, r22, m, k, ax, ay, az, vx, vy, vz;
    int push;
    w1 = w1 + (c1 - w1) * al;
    w2 = w2 + (c2 - w2) * al;
    w3 = w3 + (c3 - w3) * al;
    w4 = w4 + (c4 - w4) * al;
    s->rw0 = w1; s->rw1 = w2; s->rw2 = w3; s->rw3 = w4;
    t1 = kf * w1 * w1; t2 = kf * w2 * w2; t3 = kf * w3 * w3; t4 = kf * w4 * w4;
    s->t0 = t1; s->t1 = t2; s->t2 = t3; s->t3 = t4;
    a = s->arm_a;
    ft = t1 + t2 + t3 + t4;
    cx = s->cx; cy = s->cy; cz = s->cz;
    mx = a * (-t1 + t2 + t3 - t4) + cy * ft;
    my = a * (t1 - t2 + t3 - t4) - cx * ft;
    mz = s->km_kf * (t1 + t2 - t3 - t4);
    fe0 = s->fex; fe1 = s->fey; fe2 = s->fez;
    push = fe0 != 0.0 || fe1 != 0.0 || fe2 != 0.0;
    if (push) {
        double r[9], fb0, fb1, fb2, lx, ly, lz;
        quat_rot(s, r);
        fb0 = r[0] * fe0 + r[3] * fe1 + r[6] * fe2;
        fb1 = r[1] * fe0 + r[4] * fe1 + r[7] * fe2;
        fb2 = r[2] * fe0 + r[5] * fe1 + r[8] * fe2;
        lx = s->tipx - cx; ly = s->tipy - cy; lz = s->tipz - cz;
        mx += ly * fb2 - lz * fb1;
        my += lz * fb0 - lx * fb2;
        mz += lx * fb1 - ly * fb0;
    }
    wx = s->wx; wy = s->wy; wz = s->wz;
    hh = 0.5 * h;
    wdot(s, wx, wy, wz, mx, my, mz, &d0, &d1, &d2);
    ox = wx + hh * d0; oy = wy + hh * d1; oz = wz + hh * d2;
    wdot(s, ox, oy, oz, mx, my, mz, &d0, &d1, &d2);
    ox = wx + hh * d0; oy = wy + hh * d1; oz = wz + hh * d2;
    s->dwx = d0; s->dwy = d1; s->dwz = d2;
    s->wx = wx + h * d0; s->wy = wy + h * d1; s->wz = wz + h * d2;
    n = sqrt(ox * ox + oy * oy + oz * oz);
    if (n > 1e-12) {
        double half = 0.5 * h * n, sn, bw, bx, by, bz, aw, qax, qay, qaz, qw, qx, qy, qz, nq;
        DOM(half);
        sn = sin(half) / n;
        bw = cos(half); bx = ox * sn; by = oy * sn; bz = oz * sn;
        aw = s->qw; qax = s->qx; qay = s->qy; qaz = s->qz;
        qw = aw * bw - qax * bx - qay * by - qaz * bz;
        qx = aw * bx + qax * bw + qay * bz - qaz * by;
        qy = aw * by - qax * bz + qay * bw + qaz * bx;
        qz = aw * bz + qax * by - qay * bx + qaz * bw;
        nq = sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
        DIV(nq);
        k = 1.0 / nq;
        w = qw * k; x = qx * k; y = qy * k; z = qz * k;
        s->qw = w; s->qx = x; s->qy = y; s->qz = z;
    } else {
        w = s->qw; x = s->qx; y = s->qy; z = s->qz;
    }
    r02 = 2 * (x * z + w * y); r12 = 2 * (y * z - w * x); r22 = 1 - 2 * (x * x + y * y);
    m = s->mass;
    k = -ft / m;
    if (push) {
        ax = k * r02 + fe0 / m;
        ay = k * r12 + fe1 / m;
        az = k * r22 + fe2 / m + s->g;
    } else {
        ax = k * r02 + 0.0; ay = k * r12 + 0.0; az = k * r22 + s->g;
    }
    s->ax = ax; s->ay = ay; s->az = az;
    vx = s->vx + ax * h; vy = s->vy + ay * h; vz = s->vz + az * h;
    s->vx = vx; s->vy = vy; s->vz = vz;
    s->px += vx * h; s->py += vy * h; s->pz += vz * h;
    s->time_s += h;
    return 0;
}

static double clampu(double u, double lim) {
    u = u < lim ? u : lim;
    return u > -lim ? u : -lim;
}

static double clampr(double u, double j) {
    return u > j ? j : (u < -j ? -j : u);
}

/* GeometricController.update(sp, fc_dt): the set-point in spp/spv/spa/spyaw */
int fb_fc_update(fb_state *s) {
    double r[9], r00, r01, r02, r10, r11, r12, r20, r21, r22;
    double m = s->mass, g = s->g, dt = s->fc_dt, cx = s->cx, cy = s->cy, cz = s->cz;
    double wx = s->wx, wy = s->wy, wz = s->wz, ux, uy, uz, e0, e1, e2, ev0, ev1, ev2;
    double i0, i1, i2, u, a0, a1, az, az_min, hyp, hmax, f0, f1, f2, f, n;
    double b10, b11, b12, b20, b21, b22, b30, b31, b32, yaw, c1, c2, u0, u1, u2;
    double er0, er1, er2, l0, l1, l2, hx, hy, hz, m0, m1, m2, ff;
    double a, c, kf, x, y, zz, lo, hi, t1, t2, t3, t4;
    int rc;
    quat_rot(s, r);
    r00 = r[0]; r01 = r[1]; r02 = r[2]; r10 = r[3]; r11 = r[4]; r12 = r[5];
    r20 = r[6]; r21 = r[7]; r22 = r[8];
    ux = wy * cz - wz * cy; uy = wz * cx - wx * cz; uz = wx * cy - wy * cx;
    e0 = s->px - (r00 * cx + r01 * cy + r02 * cz) - s->spp0;
    e1 = s->py - (r10 * cx + r11 * cy + r12 * cz) - s->spp1;
    e2 = s->pz - (r20 * cx + r21 * cy + r22 * cz) - s->spp2;
    ev0 = s->vx - (r00 * ux + r01 * uy + r02 * uz) - s->spv0;
    ev1 = s->vy - (r10 * ux + r11 * uy + r12 * uz) - s->spv1;
    ev2 = s->vz - (r20 * ux + r21 * uy + r22 * uz) - s->spv2;
    s->ex0 = e0; s->ex1 = e1; s->ex2 = e2;
    i0 = s->ix0; i1 = s->ix1; i2 = s->ix2;
    if (s->ki0 > 0.0 && fabs(e0) < s->int_within) { u = i0 + e0 * dt; i0 = s->ix0 = clampu(u, s->ilim0); }
    if (s->ki1 > 0.0 && fabs(e1) < s->int_within) { u = i1 + e1 * dt; i1 = s->ix1 = clampu(u, s->ilim1); }
    if (s->ki2 > 0.0 && fabs(e2) < s->int_within) { u = i2 + e2 * dt; i2 = s->ix2 = clampu(u, s->ilim2); }
    a0 = -s->kp0 * e0 - s->kv0 * ev0 - s->ki0 * i0 + s->spa0;
    a1 = -s->kp1 * e1 - s->kv1 * ev1 - s->ki1 * i1 + s->spa1;
    az = -s->kp2 * e2 - s->kv2 * ev2 - s->ki2 * i2 + s->spa2 - g;
    az_min = -0.2 * g;
    if (az > az_min) az = az_min;
    rc = call_hypot(a0, a1, &hyp);
    if (rc) return rc;
    hmax = -az * s->tan_tilt;
    if (hyp > hmax) {
        DIV(hyp);
        a0 *= hmax / hyp;
        a1 *= hmax / hyp;
    }
    f0 = m * a0; f1 = m * a1; f2 = m * az;
    f = -(f0 * r02 + f1 * r12 + f2 * r22);
    n = sqrt(f0 * f0 + f1 * f1 + f2 * f2);
    DIV(n);
    b30 = -f0 / n; b31 = -f1 / n; b32 = -f2 / n;
    yaw = s->spyaw;
    if (yaw != s->fc_yaw) {
        s->fc_yaw = yaw;
        DOM(yaw);
        s->fc_cy = cos(yaw);
        s->fc_sy = sin(yaw);
    }
    c1 = s->fc_cy; c2 = s->fc_sy;
    u0 = b31 * 0.0 - b32 * c2; u1 = b32 * c1 - b30 * 0.0; u2 = b30 * c2 - b31 * c1;
    n = sqrt(u0 * u0 + u1 * u1 + u2 * u2);
    DIV(n);
    b20 = u0 / n; b21 = u1 / n; b22 = u2 / n;
    b10 = b21 * b32 - b22 * b31; b11 = b22 * b30 - b20 * b32; b12 = b20 * b31 - b21 * b30;
    er0 = 0.5 * ((b30 * r01 + b31 * r11 + b32 * r21) - (b20 * r02 + b21 * r12 + b22 * r22));
    er1 = 0.5 * ((b10 * r02 + b11 * r12 + b12 * r22) - (b30 * r00 + b31 * r10 + b32 * r20));
    er2 = 0.5 * ((b20 * r00 + b21 * r10 + b22 * r20) - (b10 * r01 + b11 * r11 + b12 * r21));
    s->er0 = er0; s->er1 = er1; s->er2 = er2;
    if (s->kj0 > 0.0) s->ir0 = clampr(s->ir0 + er0 * dt, s->irlim0);
    if (s->kj1 > 0.0) s->ir1 = clampr(s->ir1 + er1 * dt, s->irlim1);
    if (s->kj2 > 0.0) s->ir2 = clampr(s->ir2 + er2 * dt, s->irlim2);
    l0 = -s->kr0 * er0 - s->kw0 * wx - s->kj0 * s->ir0;
    l1 = -s->kr1 * er1 - s->kw1 * wy - s->kj1 * s->ir1;
    l2 = -s->kr2 * er2 - s->kw2 * wz - s->kj2 * s->ir2;
    hx = s->fj00 * wx + s->fj01 * wy + s->fj02 * wz;
    hy = s->fj10 * wx + s->fj11 * wy + s->fj12 * wz;
    hz = s->fj20 * wx + s->fj21 * wy + s->fj22 * wz;
    m0 = s->fj00 * l0 + s->fj01 * l1 + s->fj02 * l2 + wy * hz - wz * hy;
    m1 = s->fj10 * l0 + s->fj11 * l1 + s->fj12 * l2 + wz * hx - wx * hz;
    m2 = s->fj20 * l0 + s->fj21 * l1 + s->fj22 * l2 + wx * hy - wy * hx;
    ff = s->ff;
    if (ff != 0.0) {
        m0 += ff * (-s->fsy / m) * f;
        m1 += ff * (s->fsx / m) * f;
    }
    s->fthrust = f;
    s->fm0 = m0; s->fm1 = m1; s->fm2 = m2;
    a = s->arm_a; c = s->km_kf; kf = s->kf;
    x = m0 / a; y = m1 / a; zz = m2 / c;
    lo = s->tlo; hi = s->thi;
    t1 = 0.25 * (f - x + y + zz);
    t2 = 0.25 * (f + x - y + zz);
    t3 = 0.25 * (f + x + y - zz);
    t4 = 0.25 * (f - x - y - zz);
    t1 = t1 < lo ? lo : (t1 > hi ? hi : t1);
    t2 = t2 < lo ? lo : (t2 > hi ? hi : t2);
    t3 = t3 < lo ? lo : (t3 > hi ? hi : t3);
    t4 = t4 < lo ? lo : (t4 > hi ? hi : t4);
    s->rc0 = t1 > 0.0 ? sqrt(t1 / kf) : 0.0;
    s->rc1 = t2 > 0.0 ? sqrt(t2 / kf) : 0.0;
    s->rc2 = t3 > 0.0 ? sqrt(t3 / kf) : 0.0;
    s->rc3 = t4 > 0.0 ? sqrt(t4 / kf) : 0.0;
    return 0;
}

/* Quadrotor.base_state's floats into bq..bp (quat, w, dw, acc, pos as BaseState's fields) */
void fb_base_state(fb_state *s) {
    double r[9], cx = s->cx, cy = s->cy, cz = s->cz, wx = s->wx, wy = s->wy, wz = s->wz;
    double dx = s->dwx, dy = s->dwy, dz = s->dwz, ux, uy, uz, bx, by, bz, an, ae, ad, pn, pe, pd;
    double qw = s->qw, qx = s->qx, qy = s->qy, qz = s->qz, k = sqrt(0.5);
    quat_rot(s, r);
    ux = wy * cz - wz * cy; uy = wz * cx - wx * cz; uz = wx * cy - wy * cx;
    bx = dy * cz - dz * cy + wy * uz - wz * uy;
    by = dz * cx - dx * cz + wz * ux - wx * uz;
    bz = dx * cy - dy * cx + wx * uy - wy * ux;
    an = s->ax - (r[0] * bx + r[1] * by + r[2] * bz);
    ae = s->ay - (r[3] * bx + r[4] * by + r[5] * bz);
    ad = s->az - (r[6] * bx + r[7] * by + r[8] * bz);
    pn = s->px - (r[0] * cx + r[1] * cy + r[2] * cz);
    pe = s->py - (r[3] * cx + r[4] * cy + r[5] * cz);
    pd = s->pz - (r[6] * cx + r[7] * cy + r[8] * cz);
    if (qw + qz >= 0.0) {
        s->bq0 = k * (qw + qz); s->bq1 = k * (qx + qy); s->bq2 = k * (qx - qy);
        s->bq3 = k * (qw - qz);
    } else {
        s->bq0 = -k * (qw + qz); s->bq1 = -k * (qx + qy); s->bq2 = -k * (qx - qy);
        s->bq3 = -k * (qw - qz);
    }
    s->bw0 = wx; s->bw1 = -wy; s->bw2 = -wz;
    s->bd0 = dx; s->bd1 = -dy; s->bd2 = -dz;
    s->ba0 = ae; s->ba1 = an; s->ba2 = -ad;
    s->bp0 = pe; s->bp1 = pn; s->bp2 = -pd;
}

/* One plant step of FlyingBase: the FC first (flags & 1), the body, the BaseState (flags & 2) */
int fb_step(fb_state *s, int flags) {
    int rc;
    if (flags & 1) {
        rc = fb_fc_update(s);
        if (rc) return rc;
    }
    rc = fb_quad_step(s);
    if (rc) return rc;
    if (flags & 2) fb_base_state(s);
    return 0;
}

/* Quadrotor.set_arm(ArmMass) from am_*: the mass properties about the combined COM */
int fb_set_arm(fb_state *s, double uav_mass, double jux, double juy, double juz) {
    double m = uav_mass + s->am_mt, cx, cy, cz, c2, a00, a11, a22, a01, a02, a12;
    double b00, b01, b02, b11, b12, b22, det, k;
    DIV(m);
    cx = s->am_sx / m; cy = s->am_sy / m; cz = s->am_sz / m;
    c2 = cx * cx + cy * cy + cz * cz;
    a00 = jux + s->am_ixx - m * (c2 - cx * cx);
    a11 = juy + s->am_iyy - m * (c2 - cy * cy);
    a22 = juz + s->am_izz - m * (c2 - cz * cz);
    a01 = s->am_ixy + m * cx * cy;
    a02 = s->am_ixz + m * cx * cz;
    a12 = s->am_iyz + m * cy * cz;
    b00 = a11 * a22 - a12 * a12;
    b01 = a02 * a12 - a01 * a22;
    b02 = a01 * a12 - a02 * a11;
    b11 = a00 * a22 - a02 * a02;
    b12 = a01 * a02 - a00 * a12;
    b22 = a00 * a11 - a01 * a01;
    det = a00 * b00 + a01 * b01 + a02 * b02;
    DIV(det);
    k = 1.0 / det;
    s->mass = m; s->cx = cx; s->cy = cy; s->cz = cz;
    s->j00 = a00; s->j01 = a01; s->j02 = a02; s->j11 = a11; s->j12 = a12; s->j22 = a22;
    s->i00 = b00 * k; s->i01 = b01 * k; s->i02 = b02 * k; s->i11 = b11 * k; s->i12 = b12 * k;
    s->i22 = b22 * k;
    s->tipx = s->am_tx; s->tipy = s->am_ty; s->tipz = s->am_tz;
    return 0;
}

/* the mass, first moments and inertia sums of point masses (arm_mass_from_points' loop) */
typedef struct {
    double mt, sx, sy, sz, ixx, iyy, izz, ixy, ixz, iyz;
} point_sums;

static void add_point(point_sums *a, double mi, double x, double y, double zz) {
    a->mt += mi;
    a->sx += mi * x; a->sy += mi * y; a->sz += mi * zz;
    a->ixx += mi * (y * y + zz * zz);
    a->iyy += mi * (x * x + zz * zz);
    a->izz += mi * (x * x + y * y);
    a->ixy -= mi * x * y;
    a->ixz -= mi * x * zz;
    a->iyz -= mi * y * zz;
}

/* arm_mass_of_model: n segments, q[2n], offs[n], masses[n] -> am_* */
static int arm_mass(fb_state *s, int n, const double *q, const double *offs,
                    const double *masses, double seg, double d, double payload_off,
                    double payload_kg) {
    double r00 = 1.0, r01 = 0.0, r02 = 0.0, r10 = 0.0, r11 = 1.0, r12 = 0.0;
    double r20 = 0.0, r21 = 0.0, r22 = 1.0, px = 0.0, py = 0.0, pz = 0.5 * seg;
    point_sums acc = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    double x, y, zz, o, hs, tx, ty, tz;
    int k;
    for (k = 0; k < n; k++) {
        double a = q[2 * k], b = q[2 * k + 1], ca, sa, cb, sb, q10, q12, q20, q22, n0, n1, n2;
        DOM(a);
        ca = cos(a); sa = sin(a);
        DOM(b);
        cb = cos(b); sb = sin(b);
        q10 = sa * sb; q12 = -sa * cb; q20 = -ca * sb; q22 = ca * cb;
        n0 = r00 * cb + r01 * q10 + r02 * q20; n1 = r01 * ca + r02 * sa;
        n2 = r00 * sb + r01 * q12 + r02 * q22;
        r00 = n0; r01 = n1; r02 = n2;
        n0 = r10 * cb + r11 * q10 + r12 * q20; n1 = r11 * ca + r12 * sa;
        n2 = r10 * sb + r11 * q12 + r12 * q22;
        r10 = n0; r11 = n1; r12 = n2;
        n0 = r20 * cb + r21 * q10 + r22 * q20; n1 = r21 * ca + r22 * sa;
        n2 = r20 * sb + r21 * q12 + r22 * q22;
        r20 = n0; r21 = n1; r22 = n2;
        o = offs[k];
        x = px + o * r02; y = py + o * r12; zz = pz + o * r22;
        add_point(&acc, masses[k], x, y, zz + d);
        if (k < n - 1) {
            px = px + seg * r02; py = py + seg * r12; pz = pz + seg * r22;
        }
    }
    hs = 0.5 * seg;
    tx = px + hs * r02; ty = py + hs * r12; tz = pz + hs * r22;
    x = tx + payload_off * r02; y = ty + payload_off * r12; zz = tz + payload_off * r22;
    add_point(&acc, payload_kg, x, y, zz + d);
    s->am_mt = acc.mt; s->am_sx = acc.sx; s->am_sy = acc.sy; s->am_sz = acc.sz;
    s->am_ixx = acc.ixx; s->am_ixy = acc.ixy; s->am_ixz = acc.ixz; s->am_iyy = acc.iyy;
    s->am_iyz = acc.iyz; s->am_izz = acc.izz; s->am_tx = tx; s->am_ty = ty; s->am_tz = tz + d;
    return 0;
}

/* FlyingBase._update_arm on an ArmModel: arm_mass_of_model, Quadrotor.set_arm and the FC's copy
 * of the arm's moment. arm = [seg_len, d_base, payload_com_offset, payload_kg, uav mass,
 * uav inertia xx yy zz, q[2n], body_com_offset[n], body_mass[n]] */
int fb_arm_update(fb_state *s, int n, const double *arm) {
    int rc = arm_mass(s, n, arm + 8, arm + 8 + 2 * n, arm + 8 + 3 * n, arm[0], arm[1], arm[2],
                      arm[3]);
    if (rc) return rc;
    rc = fb_set_arm(s, arm[4], arm[5], arm[6], arm[7]);
    if (rc) return rc;
    s->fsx = s->am_sx; s->fsy = s->am_sy; s->fsz = s->am_sz;
    return 0;
}

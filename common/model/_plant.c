/* Compiled physics step of the simulated Phantom Omni (common.model._plant): the Python
 * step of common/hal/sim/plant.py (SimulatedOmni._integrate) with the same arithmetic in the same order;
 * tests/test_sim.py holds the two equal.  Obstacles (joint walls, sponges) are evaluated
 * at every substep; a hand's torque, sampled once per control tick, comes in as a
 * constant external torque (hand_torque below is Operator.torque's arithmetic).
 * Parameters arrive as one flat float64 buffer whose layout omni.h defines and this
 * module exports as LAYOUT; common/hal/sim/plant.py builds it from that.  Optional: without it the Python step runs.
 */
#include "omni.h"

/* solve_sym3 of common/model/dynamics.py: M x = b for symmetric M by the adjugate */
static void solve_sym3(const double *m, const double *b, double *x) {
    double m11 = m[0], m12 = m[1], m13 = m[2], m22 = m[3], m23 = m[4], m33 = m[5];
    double a11 = m22 * m33 - m23 * m23;
    double a12 = m13 * m23 - m12 * m33;
    double a13 = m12 * m23 - m13 * m22;
    double a22 = m11 * m33 - m13 * m13;
    double a23 = m12 * m13 - m11 * m23;
    double a33 = m11 * m22 - m12 * m12;
    double det = m11 * a11 + m12 * a12 + m13 * a13;
    double inv = 1.0 / det;
    x[0] = (a11 * b[0] + a12 * b[1] + a13 * b[2]) * inv;
    x[1] = (a12 * b[0] + a22 * b[1] + a23 * b[2]) * inv;
    x[2] = (a13 * b[0] + a23 * b[1] + a33 * b[2]) * inv;
}

static double det3(const double *c0, const double *c1, const double *c2) {
    return (c0[0] * (c1[1] * c2[2] - c2[1] * c1[2]) - c1[0] * (c0[1] * c2[2] - c2[1] * c0[2])
            + c2[0] * (c0[1] * c1[2] - c1[1] * c0[2]));
}

/* dynamics._solve_small: g x = b for n = 1..3 by Cramer's rule (g row-major, n x n) */
static void solve_small(int n, double g[3][3], const double *b, double *x) {
    if (n == 1) { x[0] = b[0] / g[0][0]; return; }
    if (n == 2) {
        double det = g[0][0] * g[1][1] - g[0][1] * g[1][0];
        x[0] = (b[0] * g[1][1] - g[0][1] * b[1]) / det;
        x[1] = (g[0][0] * b[1] - b[0] * g[1][0]) / det;
        return;
    }
    double cols[3][3];
    for (int j = 0; j < 3; j++) for (int i = 0; i < 3; i++) cols[j][i] = g[i][j];
    double det = det3(cols[0], cols[1], cols[2]);
    for (int i = 0; i < 3; i++) {
        const double *c[3] = {cols[0], cols[1], cols[2]};
        c[i] = b;
        x[i] = det3(c[0], c[1], c[2]) / det;
    }
}

/* dynamics.impact: the inelastic impact's velocity change, active sets smallest first */
static void impact(const double *m, double cons[3][4], int cnt, const double *v, double *d) {
    static const int subsets[7] = {1, 2, 4, 3, 5, 6, 7};
    double n[3][3], w[3][3], b[3], g[3][3];
    int any = 0;
    d[0] = d[1] = d[2] = 0.0;
    for (int i = 0; i < cnt; i++) {
        for (int j = 0; j < 3; j++) n[i][j] = cons[i][j] * cons[i][3];
        solve_sym3(m, n[i], w[i]);
        b[i] = n[i][0] * v[0] + n[i][1] * v[1] + n[i][2] * v[2];
        if (b[i] > 0.0) any = 1;
    }
    if (!any) return;
    for (int i = 0; i < cnt; i++)
        for (int j = 0; j < cnt; j++) g[i][j] = n[i][0] * w[j][0] + n[i][1] * w[j][1] + n[i][2] * w[j][2];
    for (int s = 0; s < 7; s++) {
        int sub = subsets[s];
        if (sub >> cnt) continue;
        int act[3], na = 0;
        for (int i = 0; i < cnt; i++) if (sub >> i & 1) act[na++] = i;
        double gs[3][3], bs[3], mu[3];
        for (int i = 0; i < na; i++) {
            bs[i] = b[act[i]];
            for (int j = 0; j < na; j++) gs[i][j] = g[act[i]][act[j]];
        }
        solve_small(na, gs, bs, mu);
        int neg = 0;
        for (int i = 0; i < na; i++) if (mu[i] < 0.0) neg = 1;
        if (neg) continue;
        double dd[3] = {0.0, 0.0, 0.0};
        for (int i = 0; i < na; i++) {
            dd[0] += mu[i] * w[act[i]][0];
            dd[1] += mu[i] * w[act[i]][1];
            dd[2] += mu[i] * w[act[i]][2];
        }
        int ok = 1;
        for (int i = 0; i < cnt && ok; i++) {
            if (sub >> i & 1) continue;
            double r = b[i] - (n[i][0] * dd[0] + n[i][1] * dd[1] + n[i][2] * dd[2]);
            if (r > 1e-12 * (1.0 + fabs(b[i]))) ok = 0;
        }
        if (ok) { d[0] = dd[0]; d[1] = dd[1]; d[2] = dd[2]; return; }
    }
}

/* dynamics.kinetic: 1/2 v' M v, M by its six entries */
static double kinetic(const double *m, double v1, double v2, double v3) {
    return 0.5 * (v1 * (m[0] * v1 + m[1] * v2 + m[2] * v3) + v2 * (m[1] * v1 + m[3] * v2 + m[4] * v3)
                  + v3 * (m[2] * v1 + m[4] * v2 + m[5] * v3));
}

/* dynamics.potential: V(q) with dV/dq = N(q) */
static double potential(const double *k, double q2, double q3) {
    double a = q2 - OMNI_HALF_PI;
    return k[7] * (sin(q2) - 1.0) + 0.5 * k[9] * a * a + k[8] * (1.0 - cos(q3));
}

/* JointLimits.project: clamp q, then an impact in the metric of M on each stop hit, the
 * event held to the energy T + V it found */
static int project(const double *P, double *q, double *qd) {
    const double *lo = P + P_LO, *hi = P + P_HI;
    const double *k = P + P_K;
    double elo = P[P_ELO], ehi = P[P_EHI];
    double cons[3][4];
    int nc = 0;
    double mb[9];
    omni_mass_bias(k, P[P_PRINTED] != 0.0, q[1], q[2], 0.0, 0.0, 0.0, mb);
    double e_before = kinetic(mb, qd[0], qd[1], qd[2]) + potential(k, q[1], q[2]);
    for (int i = 0; i < 2; i++) {
        if (q[i] < lo[i] || q[i] > hi[i]) {
            int upper = q[i] > hi[i];
            q[i] = upper ? hi[i] : lo[i];
            cons[nc][0] = i == 0; cons[nc][1] = i == 1; cons[nc][2] = 0.0; cons[nc][3] = upper ? 1.0 : -1.0;
            nc++;
        }
    }
    double q3_lo = lo[2] > q[1] + elo ? lo[2] : q[1] + elo;
    double q3_hi = hi[2] < q[1] + ehi ? hi[2] : q[1] + ehi;
    if (q[2] < q3_lo) {
        q[2] = q3_lo;
        int elbow = q3_lo > lo[2];
        cons[nc][0] = 0.0; cons[nc][1] = elbow ? -1.0 : 0.0; cons[nc][2] = 1.0; cons[nc][3] = -1.0;
        nc++;
    } else if (q[2] > q3_hi) {
        q[2] = q3_hi;
        int elbow = q3_hi < hi[2];
        cons[nc][0] = 0.0; cons[nc][1] = elbow ? -1.0 : 0.0; cons[nc][2] = 1.0; cons[nc][3] = 1.0;
        nc++;
    }
    if (nc == 0) return 1;
    omni_mass_bias(k, P[P_PRINTED] != 0.0, q[1], q[2], 0.0, 0.0, 0.0, mb);
    double d[3];
    impact(mb, cons, nc, qd, d);
    double restitution = P[P_RESTITUTION];
    double e1 = 1.0 + restitution;
    double v1 = qd[0], v2 = qd[1], v3 = qd[2];
    qd[0] = v1 - e1 * d[0];
    qd[1] = v2 - e1 * d[1];
    qd[2] = v3 - e1 * d[2];
    double v_cl = potential(k, q[1], q[2]);
    double p1 = v1 - d[0], p2 = v2 - d[1], p3 = v3 - d[2];
    double t_in = kinetic(mb, p1, p2, p3);
    double budget = e_before - v_cl - t_in;
    if (kinetic(mb, qd[0], qd[1], qd[2]) + v_cl <= e_before) return 1;
    double k_d = kinetic(mb, d[0], d[1], d[2]);
    if (budget > 0.0 && k_d > 0.0) {
        double r = sqrt(budget / k_d);
        if (r < restitution) {
            qd[0] = p1 - r * d[0];
            qd[1] = p2 - r * d[1];
            qd[2] = p3 - r * d[2];
        }
        return 1;
    }
    double s = (e_before > v_cl && t_in > 0.0) ? sqrt((e_before - v_cl) / t_in) : 0.0;
    if (s < 1.0) {
        qd[0] = s * p1;
        qd[1] = s * p2;
        qd[2] = s * p3;
    }
    return 1;
}

static int obstacles(const double *P, int n_obst, const double *q, const double *qd, double *out) {
    int mask = 0;
    for (int i = 0; i < n_obst; i++) {
        const double *o = P + HEAD_LEN + OBST_LEN * i;
        double stiff = o[O_STIFF], damp = o[O_DAMP], fric = o[O_FRIC];
        if (o[O_KIND] == 0.0) {
            int j = (int)o[O_JOINT];
            if (o[O_UPPER] != 0.0) {
                double pen = q[j] - o[O_POS];
                if (pen <= 0.0) continue;
                double f = stiff * pen + damp * qd[j];
                if (f > 0.0) out[j] -= f;
            } else {
                double pen = o[O_POS] - q[j];
                if (pen <= 0.0) continue;
                double f = stiff * pen - damp * qd[j];
                if (f > 0.0) out[j] += f;
            }
            mask |= 1 << i;
        } else {
            const double *pt = o + O_POINT, *n = o + O_NORMAL;
            double q1 = q[0], q2 = q[1], q3 = q[2];
            double r = OMNI_LINK_1 * cos(q2) + OMNI_LINK_2 * sin(q3);
            double x0 = -sin(q1) * r;
            double x1 = OMNI_LINK_2 - OMNI_LINK_2 * cos(q3) + OMNI_LINK_1 * sin(q2);
            double x2 = -OMNI_LINK_1 + cos(q1) * r;
            double depth = -((x0 - pt[0]) * n[0] + (x1 - pt[1]) * n[1] + (x2 - pt[2]) * n[2]);
            if (depth <= 0.0) continue;
            double s1 = sin(q1), c1 = cos(q1), s2 = sin(q2), c2 = cos(q2), s3 = sin(q3), c3 = cos(q3);
            double rr = OMNI_LINK_1 * c2 + OMNI_LINK_2 * s3;
            double J[9] = {-c1 * rr, s1 * OMNI_LINK_1 * s2, -s1 * OMNI_LINK_2 * c3,
                           0.0, OMNI_LINK_1 * c2, OMNI_LINK_2 * s3,
                           -s1 * rr, -c1 * OMNI_LINK_1 * s2, c1 * OMNI_LINK_2 * c3};
            double v0 = J[0] * qd[0] + J[1] * qd[1] + J[2] * qd[2];
            double v1 = J[3] * qd[0] + J[4] * qd[1] + J[5] * qd[2];
            double v2 = J[6] * qd[0] + J[7] * qd[1] + J[8] * qd[2];
            double vn = v0 * n[0] + v1 * n[1] + v2 * n[2];
            double fn = stiff * depth - damp * vn;
            if (fn < 0.0) fn = 0.0;
            double f0 = fn * n[0] - fric * (v0 - vn * n[0]);
            double f1 = fn * n[1] - fric * (v1 - vn * n[1]);
            double f2 = fn * n[2] - fric * (v2 - vn * n[2]);
            out[0] += J[0] * f0 + J[3] * f1 + J[6] * f2;
            out[1] += J[1] * f0 + J[4] * f1 + J[7] * f2;
            out[2] += J[2] * f0 + J[5] * f1 + J[8] * f2;
            mask |= 1 << i;
        }
    }
    return mask;
}

static int get3_fast(PyObject *seq, double *out) {
    for (int i = 0; i < 3; i++) {
        PyObject *x = PySequence_Fast_GET_ITEM(seq, i);
        out[i] = PyFloat_AsDouble(x);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* n semi-implicit Euler steps of the plant, in place on q and qd; returns the obstacle
 * mask of the last step, *at_stop and the environment torque e of the last step */
static int steps(const double *P, double *q, double *qd, long n, double h, const double *tau,
                 const double *ext, int *at_stop_out, double *e) {
    const double *k = P + P_K;
    double k5 = k[5], k6 = k[6];
    const double *visc = P + P_VISC, *coul = P + P_COUL;
    double inv_vb = P[P_INV_VB];
    const double *lo = P + P_LO, *hi = P + P_HI;
    double elo = P[P_ELO], ehi = P[P_EHI];
    int printed = P[P_PRINTED] != 0.0;
    int n_obst = (int)P[P_NOBST];
    int at_stop = 0, mask = 0;
    double mb[9];
    e[0] = ext[0]; e[1] = ext[1]; e[2] = ext[2];
    for (long step = 0; step < n; step++) {
        e[0] = ext[0]; e[1] = ext[1]; e[2] = ext[2];
        if (n_obst) mask = obstacles(P, n_obst, q, qd, e);
        double qd1 = qd[0], qd2 = qd[1], qd3 = qd[2];
        omni_mass_bias(k, printed, q[1], q[2], qd1, qd2, qd3, mb);
        double m11 = mb[0], m12 = mb[1], m23 = mb[4];
        double r1 = tau[0] + e[0] - mb[6] - visc[0] * qd1 - coul[0] * tanh(qd1 * inv_vb);
        double r2 = tau[1] + e[1] - mb[7] - visc[1] * qd2 - coul[1] * tanh(qd2 * inv_vb);
        double r3 = tau[2] + e[2] - mb[8] - visc[2] * qd3 - coul[2] * tanh(qd3 * inv_vb);
        /* adjugate solve of the symmetric M (m13 = 0, m22 = k6, m33 = k7) */
        double a11 = k5 * k6 - m23 * m23;
        double a12 = -m12 * k6;
        double a13 = m12 * m23;
        double a22 = m11 * k6;
        double a23 = -m11 * m23;
        double a33 = m11 * k5 - m12 * m12;
        double inv = h / (m11 * a11 + m12 * a12);
        qd1 += (a11 * r1 + a12 * r2 + a13 * r3) * inv;
        qd2 += (a12 * r1 + a22 * r2 + a23 * r3) * inv;
        qd3 += (a13 * r1 + a23 * r2 + a33 * r3) * inv;
        double q1 = q[0] + h * qd1;
        double q2 = q[1] + h * qd2;
        double q3 = q[2] + h * qd3;
        q[0] = q1; q[1] = q2; q[2] = q3;
        qd[0] = qd1; qd[1] = qd2; qd[2] = qd3;
        if (!(lo[0] <= q1 && q1 <= hi[0] && lo[1] <= q2 && q2 <= hi[1] && lo[2] <= q3 && q3 <= hi[2]
              && elo <= q3 - q2 && q3 - q2 <= ehi))
            at_stop = project(P, q, qd);
        else
            at_stop = 0;
    }
    *at_stop_out = at_stop;
    return mask;
}

/* integrate(params: bytes, q: list, qd: list, n: int, h: float, tau: tuple, ext: tuple,
 *           t: float, quantum: float)
 *   -> (t_after, mask, at_stop, e1, e2, e3, m1, m2, m3)
 * q and qd are updated in place; t_after is t plus n times h, added one step at a time as
 * the Python step does; m is q read through encoders of resolution ``quantum`` (0: exact),
 * rounded half to even as Python's round(). */
static PyObject *integrate(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 9 || !PyBytes_Check(args[0]) || !PyList_Check(args[1]) || !PyList_Check(args[2])
        || PyList_GET_SIZE(args[1]) != 3 || PyList_GET_SIZE(args[2]) != 3 || !PyTuple_Check(args[5])
        || !PyTuple_Check(args[6]) || PyTuple_GET_SIZE(args[5]) != 3 || PyTuple_GET_SIZE(args[6]) != 3) {
        PyErr_SetString(PyExc_TypeError, "integrate(params, q, qd, n, h, tau, ext, t, quantum)");
        return NULL;
    }
    if (PyBytes_GET_SIZE(args[0]) != (Py_ssize_t)(sizeof(double) * (HEAD_LEN + OBST_LEN * MAX_OBST))) {
        PyErr_SetString(PyExc_ValueError, "bad parameter buffer");
        return NULL;
    }
    const double *P = (const double *)PyBytes_AS_STRING(args[0]);
    double q[3], qd[3], tau[3], ext[3], e[3];
    if (get3_fast(args[1], q) || get3_fast(args[2], qd) || get3_fast(args[5], tau) || get3_fast(args[6], ext)) return NULL;
    long n = PyLong_AsLong(args[3]);
    double h = PyFloat_AsDouble(args[4]);
    double t = PyFloat_AsDouble(args[7]);
    double quantum = PyFloat_AsDouble(args[8]);
    if (PyErr_Occurred()) return NULL;
    int at_stop = 0;
    int mask = steps(P, q, qd, n, h, tau, ext, &at_stop, e);
    for (long i = 0; i < n; i++) t += h;
    for (int i = 0; i < 3; i++) {
        PyObject *a = PyFloat_FromDouble(q[i]), *b = PyFloat_FromDouble(qd[i]);
        if (!a || !b) { Py_XDECREF(a); Py_XDECREF(b); return NULL; }
        PyList_SetItem(args[1], i, a);
        PyList_SetItem(args[2], i, b);
    }
    double m[3];
    for (int i = 0; i < 3; i++) m[i] = quantum > 0.0 ? rint(q[i] / quantum) * quantum : q[i];
    PyObject *items[7] = {PyFloat_FromDouble(t), PyLong_FromLong(mask), PyLong_FromLong(at_stop),
                          PyFloat_FromDouble(e[0]), PyFloat_FromDouble(e[1]), PyFloat_FromDouble(e[2]),
                          omni_tuple3(m[0], m[1], m[2])};
    return omni_tuple(7, items);
}

/* hand_torque(spec: bytes, table: buffer of float64, j: int, dt: float, q: list, qd: list) -> (e1, e2, e3)
 * Operator.torque of common/sim.py once its sample is found: table[j:j+6] = (r, r'), spec =
 * (K1..K3, B1..B3, gravity_support, k8, k9, k10), same arithmetic in the same order. */
static PyObject *hand_torque(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6 || !PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) != 10 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_TypeError, "hand_torque(spec, table, j, dt, q, qd)");
        return NULL;
    }
    const double *c = (const double *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t j = PyLong_AsSsize_t(args[2]);
    double dt = PyFloat_AsDouble(args[3]);
    double q[3], qd[3];
    if (PyErr_Occurred() || omni_get3(args[4], q) || omni_get3(args[5], qd)) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_SIMPLE) < 0) return NULL;
    if (j < 0 || (j + 6) * (Py_ssize_t)sizeof(double) > view.len) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_IndexError, "sample outside the table");
        return NULL;
    }
    const double *r = (const double *)view.buf + j;
    double r1 = r[0], r2 = r[1], r3 = r[2], rd1 = r[3], rd2 = r[4], rd3 = r[5];
    PyBuffer_Release(&view);
    double K1 = c[0], K2 = c[1], K3 = c[2], B1 = c[3], B2 = c[4], B3 = c[5], s = c[6];
    double g[3];
    omni_gravity(c, q[1], q[2], g);  /* c[7..9] hold k8, k9, k10 at their offsets in k */
    double g2 = g[1], g3 = g[2];
    return omni_tuple3(K1 * (r1 + rd1 * dt - q[0]) + B1 * (rd1 - qd[0]),
                         K2 * (r2 + rd2 * dt - q[1]) + B2 * (rd2 - qd[1]) + s * g2,
                         K3 * (r3 + rd3 * dt - q[2]) + B3 * (rd3 - qd[2]) + s * g3);
}

static PyMethodDef methods[] = {
    {"hand_torque", (PyCFunction)(void (*)(void))hand_torque, METH_FASTCALL, "the simulated hand's torque"},
    {"integrate", (PyCFunction)(void (*)(void))integrate, METH_FASTCALL, "n physics steps in place"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_plant", NULL, -1, methods};

PyMODINIT_FUNC PyInit__plant(void) {
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    PyObject *layout = PyDict_New();
    if (!layout) { Py_DECREF(m); return NULL; }
#define OMNI_EXPORT(name) { \
        PyObject *v = PyLong_FromLong(name); \
        int rc = v ? PyDict_SetItemString(layout, #name, v) : -1; \
        Py_XDECREF(v); \
        if (rc < 0) { Py_DECREF(layout); Py_DECREF(m); return NULL; } }
    OMNI_LAYOUT_ITEMS(OMNI_EXPORT)
#undef OMNI_EXPORT
    if (PyModule_AddObject(m, "LAYOUT", layout) < 0) { Py_DECREF(layout); Py_DECREF(m); return NULL; }
    return m;
}

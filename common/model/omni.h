/* The Phantom Omni's model in C, once: M(q) and h = C(q, q')q' + N(q) of eqs 5-7 with the
 * arithmetic, in the same order, of common/model/dynamics.py (mass_and_bias, gravity3),
 * which is the reference; tests hold the compiled kernels equal to it bit for bit.
 * Used by the compiled plant (_plant.c; the control laws are compiled from their Python by
 * mypyc), built with -ffp-contract=off so that no multiply-add is fused where Python rounds
 * twice.  Also here: the layout of the plant's flat parameter buffer, defined once and
 * exported to Python as _plant.LAYOUT, which builds the buffer from it. */
#ifndef TELEOP_OMNI_H
#define TELEOP_OMNI_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define OMNI_HALF_PI 1.5707963267948966
#define OMNI_LINK_1 0.135
#define OMNI_LINK_2 0.135

/* mb = (m11, m12, m13, m22, m23, m33, h1, h2, h3); k = k1..k10 (0-based) */
static inline void omni_mass_bias(const double *k, int printed, double q2, double q3,
                                  double qd1, double qd2, double qd3, double *mb) {
    double s2 = sin(q2), c2 = cos(q2), s3 = sin(q3), c3 = cos(q3);
    double k3 = k[2], k4 = k[3];
    double s22 = 2.0 * s2 * c2;
    double k3s33 = 2.0 * k3 * s3 * c3;
    double hk4 = 0.5 * k4;
    double hk4c2c3 = hk4 * c2 * c3;
    double a = k[1] * s22 + hk4 * s2 * s3;
    double b = -k3s33 + hk4c2c3;
    double b13 = printed ? -k3s33 - hk4c2c3 : b;
    double hk4c23 = hk4 * (c2 * c3 + s2 * s3);
    mb[0] = k[0] + k[1] * (1.0 - 2.0 * s2 * s2) + k3 * (1.0 - 2.0 * s3 * s3) + k4 * c2 * s3;
    mb[1] = k[4] * s2;
    mb[2] = 0.0;
    mb[3] = k[5];
    mb[4] = -hk4 * (s2 * c3 - c2 * s3);
    mb[5] = k[6];
    mb[6] = -2.0 * a * qd1 * qd2 + (b + b13) * qd1 * qd3 + k[4] * c2 * qd2 * qd2;
    mb[7] = a * qd1 * qd1 + hk4c23 * qd3 * qd3 + k[7] * c2 + k[9] * (q2 - OMNI_HALF_PI);
    mb[8] = -b13 * qd1 * qd1 - hk4c23 * qd2 * qd2 + k[8] * s3;
}

/* N(q), eq 7: (0, g2, g3) */
static inline void omni_gravity(const double *k, double q2, double q3, double *g) {
    g[0] = 0.0;
    g[1] = k[7] * cos(q2) + k[9] * (q2 - OMNI_HALF_PI);
    g[2] = k[8] * sin(q3);
}

/* a tuple of n objects, stolen (NULL if any is NULL, the others released): what
 * Py_BuildValue makes, without parsing a format string on every call */
static inline PyObject *omni_tuple(int n, PyObject **items) {
    PyObject *t = NULL;
    for (int i = 0; i < n; i++)
        if (items[i] == NULL) goto fail;
    t = PyTuple_New(n);
    if (t == NULL) goto fail;
    for (int i = 0; i < n; i++) PyTuple_SET_ITEM(t, i, items[i]);
    return t;
fail:
    for (int i = 0; i < n; i++) Py_XDECREF(items[i]);
    return NULL;
}

static inline PyObject *omni_tuple3(double a, double b, double c) {
    PyObject *items[3] = {PyFloat_FromDouble(a), PyFloat_FromDouble(b), PyFloat_FromDouble(c)};
    return omni_tuple(3, items);
}

/* three floats from a tuple (the hot path) or any sequence of three */
static inline int omni_get3(PyObject *seq, double *out) {
    if (PyTuple_Check(seq) && PyTuple_GET_SIZE(seq) == 3) {
        for (int i = 0; i < 3; i++) {
            out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(seq, i));
            if (out[i] == -1.0 && PyErr_Occurred()) return -1;
        }
        return 0;
    }
    PyObject *fast = PySequence_Fast(seq, "expected a sequence of 3 floats");
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 3) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "expected 3 values");
        return -1;
    }
    for (int i = 0; i < 3; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) { Py_DECREF(fast); return -1; }
    }
    Py_DECREF(fast);
    return 0;
}

/* The plant's parameter buffer (float64): a head, then MAX_OBST obstacle records. */
#define P_K 0          /* k1..k10 */
#define P_VISC 10      /* viscous friction, 3 */
#define P_COUL 13      /* Coulomb friction, 3 */
#define P_INV_VB 16    /* 1 / Coulomb regularisation velocity */
#define P_LO 17        /* lower joint limits, 3 */
#define P_HI 20        /* upper joint limits, 3 */
#define P_ELO 23       /* lower limit of q3 - q2 */
#define P_EHI 24       /* upper limit of q3 - q2 */
#define P_PRINTED 26   /* 1: eq 6 as printed */
#define P_NOBST 27     /* number of obstacles */
#define P_RESTITUTION 25 /* coefficient of restitution at the hard stops */
#define HEAD_LEN 28
#define MAX_OBST 16
#define O_KIND 0       /* 0 joint wall, 1 sponge */
#define O_JOINT 1
#define O_UPPER 2
#define O_POS 3
#define O_POINT 4      /* 3 */
#define O_NORMAL 7     /* 3 */
#define O_STIFF 10
#define O_DAMP 11
#define O_FRIC 12
#define OBST_LEN 13

#define OMNI_LAYOUT_ITEMS(X) \
    X(P_K) X(P_VISC) X(P_COUL) X(P_INV_VB) X(P_LO) X(P_HI) X(P_ELO) X(P_EHI) X(P_RESTITUTION) \
    X(P_PRINTED) X(P_NOBST) X(HEAD_LEN) X(MAX_OBST) X(O_KIND) X(O_JOINT) X(O_UPPER) X(O_POS) \
    X(O_POINT) X(O_NORMAL) X(O_STIFF) X(O_DAMP) X(O_FRIC) X(OBST_LEN)

#endif

/* Compiled kernels of the control core (common.model._control), optional: the arithmetic of
 *   computed_torque_pd  (common/core/control.py: eq 13 with the u of eq 16; M and h from
 *                        omni.h, the C twin of common/model/dynamics.mass_and_bias)
 *   tracking_step       (common/core/estimation.py: JointStateEstimator.update's correction)
 * in the same order as the Python, which stays the reference: tests/test_control.py and
 * tests/test_estimation.py hold the two equal, and TELEOP_PURE_PYTHON=1 runs the Python.
 * Built with -ffp-contract=off so that no multiply-add is fused where Python rounds twice.
 */
#include "omni.h"

/* computed_torque_pd(k: bytes (10 float64), printed: bool, kp, kd, q, qd, qdd_ff, e, ed)
 *   -> M(q) (qdd_ff + kd e' + kp e) + C(q, q') q' + N(q), all 3-tuples */
static PyObject *computed_torque_pd(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 9 || !PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) != 10 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_TypeError, "computed_torque_pd(k, printed, kp, kd, q, qd, qdd_ff, e, ed)");
        return NULL;
    }
    const double *k = (const double *)PyBytes_AS_STRING(args[0]);
    int printed = PyObject_IsTrue(args[1]);
    double q[3], qd[3], ff[3], e[3], ed[3], kp[3], kd[3];
    if (printed < 0 || omni_get3(args[2], kp) || omni_get3(args[3], kd) || omni_get3(args[4], q) || omni_get3(args[5], qd)
        || omni_get3(args[6], ff) || omni_get3(args[7], e) || omni_get3(args[8], ed))
        return NULL;
    /* pd_acceleration */
    double u1 = ff[0] + kd[0] * ed[0] + kp[0] * e[0];
    double u2 = ff[1] + kd[1] * ed[1] + kp[1] * e[1];
    double u3 = ff[2] + kd[2] * ed[2] + kp[2] * e[2];
    double mb[9];
    omni_mass_bias(k, printed, q[1], q[2], qd[0], qd[1], qd[2], mb);
    double m11 = mb[0], m12 = mb[1], m13 = mb[2], m22 = mb[3], m23 = mb[4], m33 = mb[5];
    double h1 = mb[6], h2 = mb[7], h3 = mb[8];
    /* computed_torque */
    return Py_BuildValue("(ddd)", m11 * u1 + m12 * u2 + m13 * u3 + h1,
                         m12 * u1 + m22 * u2 + m23 * u3 + h2,
                         m13 * u1 + m23 * u2 + m33 * u3 + h3);
}

/* tracking_step(x: list, v: list, a: list, q: tuple, dt, (alpha, beta, gamma))
 *   -> ((x1, x2, x3), (v1, v2, v3), (a1, a2, a3)); x, v, a updated in place */
static PyObject *tracking_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "tracking_step(x, v, a, q, dt, (alpha, beta, gamma))");
        return NULL;
    }
    PyObject *lists[3] = {args[0], args[1], args[2]};
    double s[3][3];
    for (int j = 0; j < 3; j++) {
        if (!PyList_Check(lists[j]) || PyList_GET_SIZE(lists[j]) != 3) {
            PyErr_SetString(PyExc_TypeError, "x, v, a must be lists of 3 floats");
            return NULL;
        }
        for (int i = 0; i < 3; i++) {
            s[j][i] = PyFloat_AsDouble(PyList_GET_ITEM(lists[j], i));
            if (s[j][i] == -1.0 && PyErr_Occurred()) return NULL;
        }
    }
    double q[3], g[3];
    if (omni_get3(args[3], q) || omni_get3(args[5], g)) return NULL;
    double dt = PyFloat_AsDouble(args[4]), alpha = g[0], beta = g[1], gamma = g[2];
    if (PyErr_Occurred()) return NULL;
    double hdt2 = 0.5 * dt * dt;
    double *x = s[0], *v = s[1], *a = s[2];
    for (int i = 0; i < 3; i++) {
        double r = q[i] - (x[i] + dt * v[i] + hdt2 * a[i]);
        x[i] += dt * v[i] + hdt2 * a[i] + alpha * r;
        v[i] += dt * a[i] + beta * r;
        a[i] += gamma * r;
    }
    for (int j = 0; j < 3; j++) {
        for (int i = 0; i < 3; i++) {
            PyObject *f = PyFloat_FromDouble(s[j][i]);
            if (!f) return NULL;
            PyList_SetItem(lists[j], i, f);
        }
    }
    return Py_BuildValue("((ddd)(ddd)(ddd))", x[0], x[1], x[2], v[0], v[1], v[2], a[0], a[1], a[2]);
}

static PyMethodDef methods[] = {
    {"computed_torque_pd", (PyCFunction)(void (*)(void))computed_torque_pd, METH_FASTCALL,
     "eq 13 with the PD acceleration of eq 16"},
    {"tracking_step", (PyCFunction)(void (*)(void))tracking_step, METH_FASTCALL,
     "one correction of the alpha-beta-gamma tracking filter"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_control", NULL, -1, methods};

PyMODINIT_FUNC PyInit__control(void) { return PyModule_Create(&module); }

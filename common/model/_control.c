/* Compiled kernels of the control core (common.model._control), optional: the arithmetic of
 *   computed_torque_pd  (common/core/control.py: eq 13 with the u of eq 16; M and h from
 *                        omni.h, the C twin of common/model/dynamics.mass_and_bias)
 * in the same order as the Python, which stays the reference: tests/test_control.py holds
 * the two equal, and TELEOP_PURE_PYTHON=1 runs the Python.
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
    return omni_tuple3(m11 * u1 + m12 * u2 + m13 * u3 + h1,
                         m12 * u1 + m22 * u2 + m23 * u3 + h2,
                         m13 * u1 + m23 * u2 + m33 * u3 + h3);
}

static PyMethodDef methods[] = {
    {"computed_torque_pd", (PyCFunction)(void (*)(void))computed_torque_pd, METH_FASTCALL,
     "eq 13 with the PD acceleration of eq 16"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_control", NULL, -1, methods};

PyMODINIT_FUNC PyInit__control(void) { return PyModule_Create(&module); }

/* The datagram decoder of common/core/wire.py (decode_reference) in C, optional
 * (common.model._wire).  decode(body: bytes) -> tuple | str | None:
 *   a tuple (type, session, peer_session, seq, t_send, answers, *payload) for a body that
 *   passes, the name of the reason for one that does not, in the reference's order, and
 *   None for a body outside the plain grammar (anything but one msgpack array of integers
 *   and floats), which the Python reference then names.  tests/test_wire.py holds the two
 *   equal over mutated datagrams.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define VERSION 3
#define HEADER 7
#define MAX_ELEMS 24
#define U63 0x7fffffffffffffffULL

enum kind { K_UINT, K_INT, K_F32, K_F64 };

typedef struct {
    enum kind k;
    uint64_t u;   /* K_UINT */
    int64_t i;    /* K_INT (negative) */
    double f;     /* K_F32, K_F64 */
} elem;

static uint64_t be(const unsigned char *p, int n) {
    uint64_t v = 0;
    for (int j = 0; j < n; j++) v = (v << 8) | p[j];
    return v;
}

/* 1: parsed; 0: outside the grammar; -1: truncated or trailing bytes (not msgpack) */
static int parse(const unsigned char *b, Py_ssize_t len, elem *e, int *count) {
    Py_ssize_t pos;
    uint64_t n;
    if (len < 1) return -1;
    if (b[0] >= 0x90 && b[0] <= 0x9f) { n = b[0] & 0x0f; pos = 1; }
    else if (b[0] == 0xdc) { if (len < 3) return -1; n = be(b + 1, 2); pos = 3; }
    else if (b[0] == 0xdd) { if (len < 5) return -1; n = be(b + 1, 4); pos = 5; }
    else return 0;
    if (n > MAX_ELEMS) return 0;  /* no valid datagram is longer: the reference names it */
    for (uint64_t j = 0; j < n; j++) {
        if (pos >= len) return -1;
        unsigned char m = b[pos];
        elem *x = &e[j];
        int size;
        if (m < 0x80) { x->k = K_UINT; x->u = m; size = 1; }
        else if (m >= 0xe0) { x->k = K_INT; x->i = (int8_t)m; size = 1; }
        else if (m >= 0xcc && m <= 0xcf) {
            size = 1 + (1 << (m - 0xcc));
            if (pos + size > len) return -1;
            x->k = K_UINT; x->u = be(b + pos + 1, size - 1);
        } else if (m >= 0xd0 && m <= 0xd3) {
            int w = 1 << (m - 0xd0);
            size = 1 + w;
            if (pos + size > len) return -1;
            uint64_t raw = be(b + pos + 1, w);
            int64_t v;
            if (w == 1) v = (int8_t)raw; else if (w == 2) v = (int16_t)raw; else if (w == 4) v = (int32_t)raw;
            else v = (int64_t)raw;
            if (v >= 0) { x->k = K_UINT; x->u = (uint64_t)v; } else { x->k = K_INT; x->i = v; }
        } else if (m == 0xca) {
            size = 5;
            if (pos + size > len) return -1;
            uint32_t raw = (uint32_t)be(b + pos + 1, 4);
            float f;
            memcpy(&f, &raw, 4);
            x->k = K_F32; x->f = f;
        } else if (m == 0xcb) {
            size = 9;
            if (pos + size > len) return -1;
            uint64_t raw = be(b + pos + 1, 8);
            double d;
            memcpy(&d, &raw, 8);
            x->k = K_F64; x->f = d;
        } else return 0;
        pos += size;
    }
    if (pos != len) return -1;
    *count = (int)n;
    return 1;
}

static int is_int(const elem *x) { return x->k == K_UINT || x->k == K_INT; }
static int is_float(const elem *x) { return x->k == K_F32 || x->k == K_F64; }
static int u_in(const elem *x, uint64_t lo) { return x->k == K_UINT && x->u >= lo && x->u <= U63; }

static PyObject *reason(const char *r) { return PyUnicode_FromString(r); }

/* the plausibility bounds of common/core/plausibility.py (Bounds.packed, 15 float64) */
static double num(const elem *x) { return x->k == K_UINT ? (double)x->u : (x->k == K_INT ? (double)x->i : x->f); }

static const char *extension(const double *B, const elem *p) {  /* energy[3] wave[3] scheme */
    for (int j = 0; j < 3; j++) { double v = num(&p[j]); if (!(0.0 <= v && v <= B[13])) return "implausible_energy"; }
    for (int j = 3; j < 6; j++) { double v = num(&p[j]); if (!(-B[14] <= v && v <= B[14])) return "implausible_wave"; }
    if (!(p[6].k == K_UINT && p[6].u <= 2)) return "implausible_scheme";
    return NULL;
}

static const char *implausible(const double *B, int mtype, const elem *p) {
    double v[9];
    for (int j = 0; j < 9; j++) v[j] = num(&p[j]);
    if (mtype == 2) {
        for (int j = 0; j < 3; j++) if (!(B[j] <= v[j] && v[j] <= B[3 + j])) return "implausible_position";
        for (int j = 3; j < 6; j++) if (!(-B[6] <= v[j] && v[j] <= B[6])) return "implausible_velocity";
        for (int j = 6; j < 9; j++) if (!(-B[7] <= v[j] && v[j] <= B[7])) return "implausible_acceleration";
        return extension(B, p + 9);
    }
    for (int j = 0; j < 3; j++) if (!(-B[8 + j] <= v[j] && v[j] <= B[8 + j])) return "implausible_position";
    for (int j = 3; j < 6; j++) if (!(-B[11] <= v[j] && v[j] <= B[11])) return "implausible_velocity";
    for (int j = 6; j < 9; j++) if (!(-B[12] <= v[j] && v[j] <= B[12])) return "implausible_acceleration";
    if (!(p[9].k == K_UINT && p[9].u <= 3)) return "implausible_status";
    return extension(B, p + 10);
}

static PyObject *decode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2 || !PyBytes_Check(args[0]) || !(args[1] == Py_None || (PyBytes_Check(args[1])
            && PyBytes_GET_SIZE(args[1]) == 15 * (Py_ssize_t)sizeof(double)))) {
        PyErr_SetString(PyExc_TypeError, "decode(body: bytes, bounds: bytes (15 float64) | None)");
        return NULL;
    }
    PyObject *arg = args[0];
    const double *B = args[1] == Py_None ? NULL : (const double *)PyBytes_AS_STRING(args[1]);
    const unsigned char *b = (const unsigned char *)PyBytes_AS_STRING(arg);
    Py_ssize_t len = PyBytes_GET_SIZE(arg);
    elem e[MAX_ELEMS];
    int n = 0;
    int rc = parse(b, len, e, &n);
    if (rc == 0) Py_RETURN_NONE;
    if (rc < 0) return reason("not_msgpack");
    if (n < HEADER) return reason("shape");
    if (!(e[0].k == K_UINT && e[0].u == VERSION)) return reason("version");
    if (!(e[1].k == K_UINT && e[1].u >= 1 && e[1].u <= 4)) return reason("type");
    int mtype = (int)e[1].u;
    int expect = (mtype == 2) ? HEADER + 16 : (mtype == 3) ? HEADER + 17 : HEADER;
    if (n != expect) return reason("length");
    if (!u_in(&e[2], 1) || !u_in(&e[3], 0) || !u_in(&e[4], 0) || !u_in(&e[6], 0)
        || ((mtype == 2 || mtype == 3) && e[4].u == 0) || !is_float(&e[5]) || !isfinite(e[5].f))
        return reason("header_field");
    /* the float and int positions of the payload (common/core/wire.py FLOATS, INTS) */
    int nf = (mtype == 2 || mtype == 3) ? 15 : 0;
    int fl[16];
    for (int j = 0; j < nf; j++) fl[j] = (mtype == 3 && j >= 9) ? j + 1 : j;
    for (int j = 0; j < nf; j++)
        if (!is_float(&e[HEADER + fl[j]]) || !isfinite(e[HEADER + fl[j]].f)) return reason("payload");
    if (mtype == 2 && !is_int(&e[HEADER + 15])) return reason("payload");
    if (mtype == 3 && (!is_int(&e[HEADER + 9]) || !is_int(&e[HEADER + 16]))) return reason("payload");
    if (e[5].k != K_F64) return reason("header_field");
    for (int j = 0; j < nf; j++)
        if (e[HEADER + fl[j]].k != K_F64) return reason("payload");
    if (B != NULL && nf) {
        const char *why = implausible(B, mtype, e + HEADER);
        if (why) return reason(why);
    }
    PyObject *out = PyTuple_New(n - 1);
    if (!out) return NULL;
    for (int j = 1; j < n; j++) {
        PyObject *v;
        const elem *x = &e[j];
        if (x->k == K_UINT) v = PyLong_FromUnsignedLongLong(x->u);
        else if (x->k == K_INT) v = PyLong_FromLongLong(x->i);
        else v = PyFloat_FromDouble(x->f);
        if (!v) { Py_DECREF(out); return NULL; }
        PyTuple_SET_ITEM(out, j - 1, v);
    }
    return out;
}

static PyMethodDef methods[] = {
    {"decode", (PyCFunction)(void (*)(void))decode, METH_FASTCALL,
     "decode(body, bounds): tuple, reason, or None (outside the plain grammar)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_wire", NULL, -1, methods};

PyMODINIT_FUNC PyInit__wire(void) { return PyModule_Create(&module); }

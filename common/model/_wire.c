/* The datagram decoder and data encoder of common/core/wire.py in C, optional
 * (common.model._wire).  decode(body: bytes, bounds) -> tuple | str | None:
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

static PyObject *decode_parsed(PyObject *self, const unsigned char *b, Py_ssize_t len, PyObject *bounds) {
    (void)self;
    if (!(bounds == Py_None || (PyBytes_Check(bounds) && PyBytes_GET_SIZE(bounds) == 15 * (Py_ssize_t)sizeof(double)))) {
        PyErr_SetString(PyExc_TypeError, "decode: bounds are bytes (15 float64) or None");
        return NULL;
    }
    const double *B = bounds == Py_None ? NULL : (const double *)PyBytes_AS_STRING(bounds);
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

static PyObject *decode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "decode(body: bytes, bounds: bytes (15 float64) | None)");
        return NULL;
    }
    return decode_parsed(self, (const unsigned char *)PyBytes_AS_STRING(args[0]), PyBytes_GET_SIZE(args[0]), args[1]);
}

/* -- CRC-32 (zlib.crc32's) ----------------------------------------------------------
 * Slicing by 8 (Kounavis and Berry, "A Systematic Approach to Building High Performance
 * Software-based CRC Generators", 2005): eight bytes a step through eight tables, several
 * times the byte-at-a-time loop, which took 6 % of a virtual run.  Little-endian loads are
 * assembled byte by byte, so the result is the same on any host. */
static uint32_t crc_table[8][256];

static void crc_init(void) {
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[0][i] = c;
    }
    for (uint32_t i = 0; i < 256; i++)
        for (int t = 1; t < 8; t++)
            crc_table[t][i] = (crc_table[t - 1][i] >> 8) ^ crc_table[0][crc_table[t - 1][i] & 0xFF];
}

static uint32_t crc32_of(const unsigned char *b, Py_ssize_t n) {
    uint32_t c = 0xFFFFFFFFu;
    while (n >= 8) {
        uint32_t lo = c ^ ((uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24);
        uint32_t hi = (uint32_t)b[4] | (uint32_t)b[5] << 8 | (uint32_t)b[6] << 16 | (uint32_t)b[7] << 24;
        c = crc_table[7][lo & 0xFF] ^ crc_table[6][(lo >> 8) & 0xFF] ^ crc_table[5][(lo >> 16) & 0xFF]
            ^ crc_table[4][lo >> 24] ^ crc_table[3][hi & 0xFF] ^ crc_table[2][(hi >> 8) & 0xFF]
            ^ crc_table[1][(hi >> 16) & 0xFF] ^ crc_table[0][hi >> 24];
        b += 8;
        n -= 8;
    }
    while (n-- > 0) c = crc_table[0][(c ^ *b++) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

static PyObject *decode_sealed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) <= 4) {
        PyErr_SetString(PyExc_TypeError, "decode_sealed(datagram: bytes of more than 4, bounds)");
        return NULL;
    }
    const unsigned char *b = (const unsigned char *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t len = PyBytes_GET_SIZE(args[0]) - 4;
    if (crc32_of(b, len) != (uint32_t)be(b + len, 4)) return reason("integrity");
    return decode_parsed(self, b, len, args[1]);
}

/* -- the encoder -------------------------------------------------------------------
 * Every element takes at most 9 bytes, so a buffer of 9 per element and the array header
 * holds any body; the writes below need no bounds check of their own. */
#define ENCODE_MAX_ELEMS 48

static inline unsigned char *put_be(unsigned char *o, unsigned char tag, uint64_t v, int w) {
    *o++ = tag;
    for (int j = w - 1; j >= 0; j--) *o++ = (unsigned char)(v >> (8 * j));
    return o;
}

static inline unsigned char *put_double(unsigned char *o, double d) {
    uint64_t raw;
    memcpy(&raw, &d, 8);
    return put_be(o, 0xcb, raw, 8);
}

/* an int as msgpack packs it: the shortest form, unsigned forms for non-negative values;
 * NULL (an exception set) for one outside -2**63..2**64-1 */
static unsigned char *put_int(unsigned char *o, PyObject *v) {
    int overflow = 0;
    long long x = PyLong_AsLongLongAndOverflow(v, &overflow);
    if (x == -1 && PyErr_Occurred()) return NULL;
    if (overflow > 0) {
        unsigned long long u = PyLong_AsUnsignedLongLong(v);
        if (u == (unsigned long long)-1 && PyErr_Occurred()) return NULL;
        return put_be(o, 0xcf, u, 8);
    }
    if (overflow < 0) {
        PyErr_SetString(PyExc_OverflowError, "int too big to convert");
        return NULL;
    }
    if (x >= 0) {
        uint64_t u = (uint64_t)x;
        if (u < 0x80) { *o++ = (unsigned char)u; return o; }
        if (u <= 0xff) return put_be(o, 0xcc, u, 1);
        if (u <= 0xffff) return put_be(o, 0xcd, u, 2);
        if (u <= 0xffffffffULL) return put_be(o, 0xce, u, 4);
        return put_be(o, 0xcf, u, 8);
    }
    if (x >= -32) { *o++ = (unsigned char)(int8_t)x; return o; }
    if (x >= -128) return put_be(o, 0xd0, (uint64_t)(uint8_t)(int8_t)x, 1);
    if (x >= -32768) return put_be(o, 0xd1, (uint64_t)(uint16_t)(int16_t)x, 2);
    if (x >= -2147483648LL) return put_be(o, 0xd2, (uint64_t)(uint32_t)(int32_t)x, 4);
    return put_be(o, 0xd3, (uint64_t)x, 8);
}

static PyObject *encode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs < 7) {
        PyErr_SetString(PyExc_TypeError, "encode(mtype, session, echo, seq, t_send, answers, seal, *groups)");
        return NULL;
    }
    Py_ssize_t count = HEADER;
    for (Py_ssize_t a = 7; a < nargs; a++) {
        PyObject *g = args[a];
        if (PyTuple_Check(g)) count += PyTuple_GET_SIZE(g);
        else if (PyLong_Check(g)) count += 1;
        else {
            PyErr_SetString(PyExc_TypeError, "encode: a group is an int or a tuple of numbers");
            return NULL;
        }
    }
    if (count > ENCODE_MAX_ELEMS) {
        PyErr_SetString(PyExc_ValueError, "encode: too many elements for a datagram");
        return NULL;
    }
    for (int a = 0; a < 6; a++)
        if (a != 4 && !PyLong_Check(args[a])) {
            PyErr_SetString(PyExc_TypeError, "encode: mtype, session, echo, seq and answers are ints");
            return NULL;
        }
    unsigned char buf[3 + 9 * ENCODE_MAX_ELEMS + 4];
    unsigned char *o = buf;
    if (count <= 15) *o++ = (unsigned char)(0x90 | count);
    else o = put_be(o, 0xdc, (uint64_t)count, 2);
    *o++ = VERSION;  /* a positive fixint */
    for (int a = 0; a < 4 && o; a++) o = put_int(o, args[a]);  /* mtype, session, echo, seq */
    if (!o) return NULL;
    double t = PyFloat_AsDouble(args[4]);
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    o = put_double(o, t);
    if (!(o = put_int(o, args[5]))) return NULL;
    int seal = PyObject_IsTrue(args[6]);
    if (seal < 0) return NULL;
    for (Py_ssize_t a = 7; a < nargs; a++) {
        PyObject *g = args[a];
        if (PyLong_Check(g)) {
            if (!(o = put_int(o, g))) return NULL;
            continue;
        }
        for (Py_ssize_t j = 0; j < PyTuple_GET_SIZE(g); j++) {
            double d = PyFloat_AsDouble(PyTuple_GET_ITEM(g, j));
            if (d == -1.0 && PyErr_Occurred()) return NULL;
            o = put_double(o, d);
        }
    }
    if (seal) {
        uint32_t c = crc32_of(buf, o - buf);
        o = put_be(o, (unsigned char)(c >> 24), c, 3);
    }
    return PyBytes_FromStringAndSize((const char *)buf, o - buf);
}

static PyMethodDef methods[] = {
    {"decode", (PyCFunction)(void (*)(void))decode, METH_FASTCALL,
     "decode(body, bounds): tuple, reason, or None (outside the plain grammar)"},
    {"decode_sealed", (PyCFunction)(void (*)(void))decode_sealed, METH_FASTCALL,
     "decode_sealed(datagram, bounds): 'integrity' when its CRC-32 trailer does not match, else decode(body, bounds)"},
    {"encode", (PyCFunction)(void (*)(void))encode, METH_FASTCALL,
     "encode(mtype, session, echo, seq, t_send, answers, seal, *groups): the body (and its CRC-32 when seal)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_wire", NULL, -1, methods};

PyMODINIT_FUNC PyInit__wire(void) {
    crc_init();
    return PyModule_Create(&module);
}

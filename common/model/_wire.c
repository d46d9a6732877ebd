/* The datagram decoder and data encoder of common/core/wire.py in C, optional
 * (common.model._wire).  decode(body: bytes, bounds) -> tuple | str | None:
 *   a tuple (type, session, peer_session, seq, t_send, answers, *payload) for a body that
 *   passes, the name of the reason for one that does not, in the reference's order, and
 *   None for a body outside the plain grammar (anything but one msgpack array of integers
 *   and floats), which the Python reference then names.  tests/test_wire.py holds the two
 *   equal over mutated datagrams.
 *
 * No field's place, kind or bound is written here: configure(table, reasons) hands over the
 * layout that common/core/datagram.py declares (datagram.table(): per message type, each
 * element's kind, least value and plausibility reason), once, at wire.py's import; the
 * bounds' values come with each call (plausibility.Bounds.packed, in the table's order).
 * What stays here is msgpack's grammar, the order of the checks, and the framing every
 * version keeps: the version first, the type second (an old peer's datagram is named by it).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define CAPACITY 64   /* the most elements a configured message may have */
#define MAX_TYPES 16
#define MAX_REASONS 16
#define U63 0x7fffffffffffffffULL

enum field_kind { F_U63 = 0, F_F64 = 1, F_INT = 2 };  /* datagram.KIND_CODES */

typedef struct {
    int code, length, data;
    unsigned char kind[CAPACITY];
    uint16_t lo[CAPACITY];
    unsigned char reason[CAPACITY];  /* 0: unchecked; else 1 + its index in reasons */
    int check_base;                  /* its first checked element's place in the packed bounds */
} layout;

static int configured, version, header_len, ntypes, max_len, nchecked;
static layout types[MAX_TYPES];
static PyObject *reasons[MAX_REASONS + 1];

enum kind { K_UINT, K_INT, K_F32, K_F64 };

typedef struct {
    enum kind k;
    uint64_t u;   /* K_UINT */
    int64_t i;    /* K_INT (negative) */
    double f;     /* K_F32, K_F64 */
} elem;

/* an 8-byte load swapped in one instruction where the host is little-endian (a double or
 * a 64-bit int: most of a datagram), else byte by byte */
static inline uint64_t be64(const unsigned char *p) {
#if defined(__GNUC__) && defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    uint64_t v;
    memcpy(&v, p, 8);
    return __builtin_bswap64(v);
#else
    uint64_t v = 0;
    for (int j = 0; j < 8; j++) v = (v << 8) | p[j];
    return v;
#endif
}

static inline uint64_t be(const unsigned char *p, int n) {
    if (n == 8) return be64(p);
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
    if (n > (uint64_t)max_len) return 0;  /* no valid datagram is longer: the reference names it */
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
            uint64_t raw = be64(b + pos + 1);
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

static PyObject *reason(const char *r) { return PyUnicode_FromString(r); }

static PyObject *named(int r) { Py_INCREF(reasons[r]); return reasons[r]; }

/* configure(table: bytes, reasons: tuple[str, ...]): the layout of datagram.table() */
static PyObject *configure(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2 || !PyBytes_Check(args[0]) || !PyTuple_Check(args[1])
        || PyTuple_GET_SIZE(args[1]) > MAX_REASONS) {
        PyErr_SetString(PyExc_TypeError, "configure(table: bytes, reasons: tuple of at most 16 str)");
        return NULL;
    }
    const unsigned char *t = (const unsigned char *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t len = PyBytes_GET_SIZE(args[0]), pos = 0;
    int nr = (int)PyTuple_GET_SIZE(args[1]);
#define U16(dst) do { if (pos + 2 > len) goto bad; (dst) = t[pos] | t[pos + 1] << 8; pos += 2; } while (0)
    int v, h, nt;
    U16(v); U16(h); U16(nt);
    if (nt < 1 || nt > MAX_TYPES || h < 2 || v > 127) goto bad;
    layout parsed[MAX_TYPES];
    int longest = 0, checked = 0;
    for (int i = 0; i < nt; i++) {
        layout *m = &parsed[i];
        U16(m->code); U16(m->length); U16(m->data);
        if (m->length > CAPACITY || m->length < h) goto bad;
        m->check_base = checked;
        for (int j = 0; j < m->length; j++) {
            int kind, lo, r;
            U16(kind); U16(lo); U16(r);
            if (kind > F_INT || r > nr || (r && j < h)) goto bad;
            m->kind[j] = (unsigned char)kind;
            m->lo[j] = (uint16_t)lo;
            m->reason[j] = (unsigned char)r;
            checked += r != 0;
        }
        if (m->length > longest) longest = m->length;
    }
    if (pos != len) goto bad;
#undef U16
    for (int i = 0; i < nr; i++)
        if (!PyUnicode_Check(PyTuple_GET_ITEM(args[1], i))) goto bad;
    for (int i = 0; i < nr; i++) {
        PyObject *r = PyTuple_GET_ITEM(args[1], i);
        Py_INCREF(r);
        Py_XSETREF(reasons[i + 1], r);
    }
    memcpy(types, parsed, sizeof parsed);
    version = v; header_len = h; ntypes = nt; max_len = longest; nchecked = checked;
    configured = 1;
    Py_RETURN_NONE;
bad:
    PyErr_SetString(PyExc_ValueError, "configure: not a layout of datagram.table()");
    return NULL;
}

static double num(const elem *x) { return x->k == K_UINT ? (double)x->u : (x->k == K_INT ? (double)x->i : x->f); }

/* the first implausible element's reason, or 0: B holds 16 bytes per checked element, a
 * float's lo and hi or an int's allowed values as a bit mask (plausibility.Bounds.packed) */
static int implausible(const unsigned char *B, const layout *m, const elem *e) {
    const unsigned char *b = B + 16 * (Py_ssize_t)m->check_base;
    for (int j = header_len; j < m->length; j++) {
        if (!m->reason[j]) continue;
        const elem *x = &e[j];
        if (m->kind[j] == F_INT) {
            uint64_t mask;
            memcpy(&mask, b, 8);  /* (little-endian, as struct "<Q" packed it: assembled below where not) */
#if !(defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__)
            mask = 0;
            for (int k = 7; k >= 0; k--) mask = (mask << 8) | b[k];
#endif
            if (!(x->k == K_UINT && x->u < 64 && (mask >> x->u) & 1)) return m->reason[j];
        } else {
            double lo, hi, v = num(x);
            memcpy(&lo, b, 8);
            memcpy(&hi, b + 8, 8);
            if (!(lo <= v && v <= hi)) return m->reason[j];
        }
        b += 16;
    }
    return 0;
}

static PyObject *decode_parsed(PyObject *self, const unsigned char *b, Py_ssize_t len, PyObject *bounds) {
    (void)self;
    if (!configured) {
        PyErr_SetString(PyExc_RuntimeError, "decode: configure() first (common.core.wire does at import)");
        return NULL;
    }
    if (!(bounds == Py_None || (PyBytes_Check(bounds) && PyBytes_GET_SIZE(bounds) == 16 * (Py_ssize_t)nchecked))) {
        PyErr_SetString(PyExc_TypeError, "decode: bounds are bytes (plausibility.Bounds.packed) or None");
        return NULL;
    }
    const unsigned char *B = bounds == Py_None ? NULL : (const unsigned char *)PyBytes_AS_STRING(bounds);
    elem e[CAPACITY];
    int n = 0;
    int rc = parse(b, len, e, &n);
    if (rc == 0) Py_RETURN_NONE;
    if (rc < 0) return reason("not_msgpack");
    if (n < header_len) return reason("shape");
    if (!(e[0].k == K_UINT && e[0].u == (uint64_t)version)) return reason("version");
    const layout *m = NULL;
    for (int i = 0; i < ntypes && e[1].k == K_UINT; i++)
        if (e[1].u == (uint64_t)types[i].code) m = &types[i];
    if (m == NULL) return reason("type");
    if (n != m->length) return reason("length");
    /* the kinds, header then payload; then the float64 widths, header then payload (the reference's order) */
    for (int j = 2; j < header_len; j++) {
        const elem *x = &e[j];
        if (m->kind[j] == F_U63 ? !(x->k == K_UINT && x->u >= m->lo[j] && x->u <= U63)
            : m->kind[j] == F_F64 ? !(is_float(x) && isfinite(x->f)) : !is_int(x))
            return reason("header_field");
    }
    for (int j = header_len; j < n; j++) {
        const elem *x = &e[j];
        if (m->kind[j] == F_F64 ? !(is_float(x) && isfinite(x->f)) : !is_int(x)) return reason("payload");
    }
    for (int j = 2; j < header_len; j++)
        if (m->kind[j] == F_F64 && e[j].k != K_F64) return reason("header_field");
    for (int j = header_len; j < n; j++)
        if (m->kind[j] == F_F64 && e[j].k != K_F64) return reason("payload");
    if (B != NULL) {
        int why = implausible(B, m, e);
        if (why) return named(why);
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
        PyErr_SetString(PyExc_TypeError, "decode(body: bytes, bounds: bytes (plausibility.Bounds.packed) | None)");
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

/* the table-driven steps from the state c (not inverted at either end) */
static uint32_t crc32_tables(uint32_t c, const unsigned char *b, Py_ssize_t n) {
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
    return c;
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
/* Carry-less multiplication (Gopal et al., "Fast CRC Computation for Generic Polynomials
 * Using PCLMULQDQ Instruction", Intel white paper 323102, 2009): the state folded over 64
 * bytes a step by multiplications modulo the polynomial, then reduced to 32 bits by
 * Barrett's method.  The constants are those of that paper for the bit-reflected CRC-32
 * (0xEDB88320), as zlib-ng and Chromium's zlib use them: x^(4*128+32) and x^(4*128-32)
 * mod P, then x^(128+32) and x^(128-32), x^64, and mu = floor(x^64 / P) with P itself.
 * A datagram's 176 bytes in some 20 ns against 110 ns by the tables (8 % of a virtual
 * run's time was these CRCs).  len >= 64 and a multiple of 16; the state in and out is
 * the tables' (not inverted). */
#include <immintrin.h>

__attribute__((target("pclmul,sse4.1")))
static uint32_t crc32_clmul(uint32_t crc, const unsigned char *buf, Py_ssize_t len) {
    const __m128i k1k2 = _mm_set_epi64x(0x01c6e41596LL, 0x0154442bd4LL);
    const __m128i k3k4 = _mm_set_epi64x(0x00ccaa009eLL, 0x01751997d0LL);
    const __m128i k5k0 = _mm_set_epi64x(0, 0x0163cd6124LL);
    const __m128i poly = _mm_set_epi64x(0x01f7011641LL, 0x01db710641LL);
    const __m128i low32 = _mm_setr_epi32(~0, 0, ~0, 0);
    __m128i x1 = _mm_loadu_si128((const __m128i *)(buf + 0x00));
    __m128i x2 = _mm_loadu_si128((const __m128i *)(buf + 0x10));
    __m128i x3 = _mm_loadu_si128((const __m128i *)(buf + 0x20));
    __m128i x4 = _mm_loadu_si128((const __m128i *)(buf + 0x30));
    __m128i x5;
    x1 = _mm_xor_si128(x1, _mm_cvtsi32_si128((int)crc));
    buf += 64;
    len -= 64;
    while (len >= 64) {  /* four lanes of 128 bits, each folded over 512 bits */
        __m128i x5 = _mm_clmulepi64_si128(x1, k1k2, 0x00), x6 = _mm_clmulepi64_si128(x2, k1k2, 0x00);
        __m128i x7 = _mm_clmulepi64_si128(x3, k1k2, 0x00), x8 = _mm_clmulepi64_si128(x4, k1k2, 0x00);
        x1 = _mm_clmulepi64_si128(x1, k1k2, 0x11);
        x2 = _mm_clmulepi64_si128(x2, k1k2, 0x11);
        x3 = _mm_clmulepi64_si128(x3, k1k2, 0x11);
        x4 = _mm_clmulepi64_si128(x4, k1k2, 0x11);
        x1 = _mm_xor_si128(_mm_xor_si128(x1, x5), _mm_loadu_si128((const __m128i *)(buf + 0x00)));
        x2 = _mm_xor_si128(_mm_xor_si128(x2, x6), _mm_loadu_si128((const __m128i *)(buf + 0x10)));
        x3 = _mm_xor_si128(_mm_xor_si128(x3, x7), _mm_loadu_si128((const __m128i *)(buf + 0x20)));
        x4 = _mm_xor_si128(_mm_xor_si128(x4, x8), _mm_loadu_si128((const __m128i *)(buf + 0x30)));
        buf += 64;
        len -= 64;
    }
    /* the four lanes into one, over 128 bits each */
    x5 = _mm_clmulepi64_si128(x1, k3k4, 0x00);
    x1 = _mm_xor_si128(_mm_xor_si128(_mm_clmulepi64_si128(x1, k3k4, 0x11), x2), x5);
    x5 = _mm_clmulepi64_si128(x1, k3k4, 0x00);
    x1 = _mm_xor_si128(_mm_xor_si128(_mm_clmulepi64_si128(x1, k3k4, 0x11), x3), x5);
    x5 = _mm_clmulepi64_si128(x1, k3k4, 0x00);
    x1 = _mm_xor_si128(_mm_xor_si128(_mm_clmulepi64_si128(x1, k3k4, 0x11), x4), x5);
    while (len >= 16) {  /* what is left, 128 bits at a time */
        x5 = _mm_clmulepi64_si128(x1, k3k4, 0x00);
        x1 = _mm_xor_si128(_mm_xor_si128(_mm_clmulepi64_si128(x1, k3k4, 0x11),
                                         _mm_loadu_si128((const __m128i *)buf)), x5);
        buf += 16;
        len -= 16;
    }
    /* 128 bits to 64 */
    x2 = _mm_clmulepi64_si128(x1, k3k4, 0x10);
    x1 = _mm_xor_si128(_mm_srli_si128(x1, 8), x2);
    x2 = _mm_srli_si128(x1, 4);
    x1 = _mm_xor_si128(_mm_clmulepi64_si128(_mm_and_si128(x1, low32), k5k0, 0x00), x2);
    /* Barrett's reduction to 32 bits */
    x2 = _mm_clmulepi64_si128(_mm_and_si128(x1, low32), poly, 0x10);
    x2 = _mm_clmulepi64_si128(_mm_and_si128(x2, low32), poly, 0x00);
    x1 = _mm_xor_si128(x1, x2);
    return (uint32_t)_mm_extract_epi32(x1, 1);
}

static int have_clmul;  /* set once by crc_init: the CPU has PCLMULQDQ and SSE4.1 */
#define CRC_SIMD_MIN 64
#endif

static uint32_t crc32_of(const unsigned char *b, Py_ssize_t n) {
    uint32_t c = 0xFFFFFFFFu;
#ifdef CRC_SIMD_MIN
    if (have_clmul && n >= CRC_SIMD_MIN) {
        Py_ssize_t chunk = n & ~(Py_ssize_t)15;
        c = crc32_clmul(c, b, chunk);
        b += chunk;
        n -= chunk;
    }
#endif
    return crc32_tables(c, b, n) ^ 0xFFFFFFFFu;
}

/* crc32(data, simd=True): the CRC-32 of data as zlib.crc32 computes it, by the carry-less
 * multiplication where the CPU has it and simd is true, else by the tables (tests hold both
 * to zlib over random data of every length) */
static PyObject *crc32_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs < 1 || nargs > 2 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "crc32(data: bytes, simd: bool = True)");
        return NULL;
    }
    const unsigned char *b = (const unsigned char *)PyBytes_AS_STRING(args[0]);
    Py_ssize_t n = PyBytes_GET_SIZE(args[0]);
    int simd = nargs < 2 ? 1 : PyObject_IsTrue(args[1]);
    if (simd < 0) return NULL;
    if (simd) return PyLong_FromUnsignedLong(crc32_of(b, n));
    return PyLong_FromUnsignedLong(crc32_tables(0xFFFFFFFFu, b, n) ^ 0xFFFFFFFFu);
}

static PyObject *crc32_simd_py(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
#ifdef CRC_SIMD_MIN
    return PyBool_FromLong(have_clmul);
#else
    Py_RETURN_FALSE;
#endif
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
#if defined(__GNUC__) && defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    *o++ = 0xcb;
    raw = __builtin_bswap64(raw);
    memcpy(o, &raw, 8);
    return o + 8;
#else
    return put_be(o, 0xcb, raw, 8);
#endif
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

/* encode(*header, seal, *groups): the header's fields after the version (their kinds those
 * of the configured layout: floats as float64, the rest ints), then groups, each an int or
 * a tuple of numbers sent as float64 */
static PyObject *encode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (!configured) {
        PyErr_SetString(PyExc_RuntimeError, "encode: configure() first (common.core.wire does at import)");
        return NULL;
    }
    const int h = header_len - 1;  /* the header's arguments; args[h] is seal */
    const unsigned char *kind = types[0].kind;  /* (every type has the one header) */
    if (nargs < h + 1) {
        PyErr_SetString(PyExc_TypeError, "encode(mtype, session, echo, seq, t_send, answers, seal, *groups)");
        return NULL;
    }
    Py_ssize_t count = header_len;
    for (Py_ssize_t a = h + 1; a < nargs; a++) {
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
    for (int a = 0; a < h; a++)
        if (kind[a + 1] != F_F64 && !PyLong_Check(args[a])) {
            PyErr_SetString(PyExc_TypeError, "encode: the header's ids and counters are ints");
            return NULL;
        }
    unsigned char buf[3 + 9 * ENCODE_MAX_ELEMS + 4];
    unsigned char *o = buf;
    if (count <= 15) *o++ = (unsigned char)(0x90 | count);
    else o = put_be(o, 0xdc, (uint64_t)count, 2);
    *o++ = (unsigned char)version;  /* a positive fixint (configure takes one below 128) */
    for (int a = 0; a < h; a++) {
        if (kind[a + 1] == F_F64) {
            double t = PyFloat_AsDouble(args[a]);
            if (t == -1.0 && PyErr_Occurred()) return NULL;
            o = put_double(o, t);
        } else if (!(o = put_int(o, args[a]))) return NULL;
    }
    int seal = PyObject_IsTrue(args[h]);
    if (seal < 0) return NULL;
    for (Py_ssize_t a = h + 1; a < nargs; a++) {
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
    {"crc32", (PyCFunction)(void (*)(void))crc32_py, METH_FASTCALL,
     "crc32(data, simd=True): zlib.crc32(data), by the datagrams' own routine"},
    {"crc32_simd", crc32_simd_py, METH_NOARGS, "crc32_simd(): True where the CRC runs by carry-less multiplication"},
    {"decode", (PyCFunction)(void (*)(void))decode, METH_FASTCALL,
     "decode(body, bounds): tuple, reason, or None (outside the plain grammar)"},
    {"decode_sealed", (PyCFunction)(void (*)(void))decode_sealed, METH_FASTCALL,
     "decode_sealed(datagram, bounds): 'integrity' when its CRC-32 trailer does not match, else decode(body, bounds)"},
    {"configure", (PyCFunction)(void (*)(void))configure, METH_FASTCALL,
     "configure(table, reasons): the layout of common.core.datagram.table() and its plausibility reasons"},
    {"encode", (PyCFunction)(void (*)(void))encode, METH_FASTCALL,
     "encode(mtype, session, echo, seq, t_send, answers, seal, *groups): the body (and its CRC-32 when seal)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_wire", NULL, -1, methods};

PyMODINIT_FUNC PyInit__wire(void) {
    crc_init();
#ifdef CRC_SIMD_MIN
    __builtin_cpu_init();
    have_clmul = __builtin_cpu_supports("pclmul") && __builtin_cpu_supports("sse4.1");
#endif
    return PyModule_Create(&module);
}

/* Trace rows as CSV text, the bytes np.savetxt writes with the trace's formats.
 *
 * np.savetxt formats each row with Python's `%` operator ("%.6f" % x and so on), some 200 ns
 * a number: 0.4 s for the 72 000 rows of a 45 s run, as long as half the loop that made them.
 * This does the same in C for the three kinds of format the traces use, "%.Nf", "%.Ng" and
 * "%d", at some 20 ns a number.
 *
 * Exactness.  Python formats a float with PyOS_double_to_string (Python/pystrtod.c, David
 * Gay's correctly rounded dtoa): the decimal it prints is the exact binary value rounded to
 * the precision, ties to even.  The fast path scales |x| by a power of ten (10^0..10^22 are
 * exact doubles), one correctly rounded multiplication or division, and rounds the result
 * to an integer.  The scaled double p is within half an ulp of the exact product, so its
 * rounding is that of the exact product unless p lies within an ulp of a half-integer; there,
 * and wherever the power of ten would not be exact, or the integer would pass 2^53, or x is
 * not finite, the number goes to PyOS_double_to_string itself.  Tests hold the output equal
 * to Python's `%` over random doubles of every magnitude, ties and decade boundaries.
 *
 * "%d": Python's `"%d" % x` prints int(x), truncated toward zero; NaN and infinities raise
 * there, and here (ValueError, OverflowError), as np.savetxt would.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

static const double POW10[23] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
static const int64_t IPOW10[19] = {1LL, 10LL, 100LL, 1000LL, 10000LL, 100000LL, 1000000LL, 10000000LL,
                                   100000000LL, 1000000000LL, 10000000000LL, 100000000000LL,
                                   1000000000000LL, 10000000000000LL, 100000000000000LL,
                                   1000000000000000LL, 10000000000000000LL, 100000000000000000LL,
                                   1000000000000000000LL};

enum { KIND_F = 0, KIND_G = 1, KIND_D = 2 };
enum { MAX_SLOW = 480, RESERVE = 512 }; /* a number's longest text; the room kept free for one */

typedef struct {
    int kind;
    int prec;
} Format;

/* |x| * 10^k, rounded to the nearest integer, when that rounding is certainly the exact
 * product's (see the top); -1 otherwise. */
static int64_t scaled_round(double ax, int k) {
    double p;
    if (k >= 0) {
        if (k > 22)
            return -1;
        p = ax * POW10[k];
    } else {
        if (-k > 22)
            return -1;
        p = ax / POW10[-k];
    }
    if (!(p < 9007199254740992.0)) /* 2^53 */
        return -1;
    double fl = floor(p);
    double frac = p - fl; /* exact */
    /* an ulp of p is at most p * 2^-52; the exact product is within half of one */
    double margin = p * 2.220446049250313e-16 + 1e-300;
    if (fabs(frac - 0.5) <= margin)
        return -1;
    return (int64_t)(frac > 0.5 ? fl + 1.0 : fl);
}

/* writes the decimal digits of v (v >= 0) at out; returns their number */
static int put_uint(char *out, int64_t v) {
    char tmp[24];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    for (int i = 0; i < n; i++)
        out[i] = tmp[n - 1 - i];
    return n;
}

/* Python's own formatting of x, appended at out (at most MAX_SLOW bytes: a %.99f of -1e308
 * has 1 + 309 + 1 + 99); returns the length, or -1 with an exception set. */
static int slow(char *out, double x, const Format *f) {
    char *s = PyOS_double_to_string(x, f->kind == KIND_F ? 'f' : 'g', f->prec, 0, NULL);
    if (s == NULL)
        return -1;
    size_t n = strlen(s);
    if (n > MAX_SLOW) {
        PyMem_Free(s);
        PyErr_SetString(PyExc_ValueError, "format_rows: a number too long for its format");
        return -1;
    }
    memcpy(out, s, n);
    PyMem_Free(s);
    return (int)n;
}

static int put_f(char *out, double x, const Format *f) {
    if (!isfinite(x) || f->prec > 15)
        return slow(out, x, f);
    double ax = fabs(x);
    int64_t r = scaled_round(ax, f->prec);
    if (r < 0)
        return slow(out, x, f);
    char *o = out;
    if (signbit(x))
        *o++ = '-'; /* Python keeps the sign of a negative that rounds to zero: -0.000000 */
    int64_t unit = IPOW10[f->prec];
    o += put_uint(o, r / unit);
    if (f->prec > 0) {
        *o++ = '.';
        int64_t frac = r % unit;
        for (int i = f->prec - 1; i >= 0; i--) {
            o[i] = (char)('0' + frac % 10);
            frac /= 10;
        }
        o += f->prec;
    }
    return (int)(o - out);
}

static int put_g(char *out, double x, const Format *f) {
    int prec = f->prec == 0 ? 1 : f->prec; /* C and Python: a precision of 0 is taken as 1 */
    if (!isfinite(x) || prec > 17)
        return slow(out, x, f);
    char *o = out;
    if (x == 0.0) { /* %g of zero: "0", or "-0" */
        if (signbit(x))
            *o++ = '-';
        *o++ = '0';
        return (int)(o - out);
    }
    double ax = fabs(x);
    int e2;
    frexp(ax, &e2);
    /* the decimal exponent, to within one: floor(log10(ax)) */
    int e10 = (int)floor((e2 - 1) * 0.30102999566398120);
    int64_t lo = IPOW10[prec - 1], hi = IPOW10[prec];
    int64_t r = -1;
    for (int tries = 0; tries < 3; tries++) {
        r = scaled_round(ax, prec - 1 - e10);
        if (r < 0)
            return slow(out, x, f);
        if (r >= hi) {
            if (r == hi) { /* rounded up to the next decade: 10^prec is 10^(prec-1) there */
                r = lo;
                e10 += 1;
                break;
            }
            e10 += 1;
        } else if (r < lo) {
            e10 -= 1;
        } else {
            break;
        }
        r = -1;
    }
    if (r < 0)
        return slow(out, x, f);
    char digits[24];
    put_uint(digits, r); /* prec digits exactly */
    int nd = prec;
    while (nd > 1 && digits[nd - 1] == '0')
        nd--; /* %g drops trailing zeros */
    if (signbit(x))
        *o++ = '-';
    if (e10 < -4 || e10 >= prec) { /* d.ddde+XX */
        *o++ = digits[0];
        if (nd > 1) {
            *o++ = '.';
            memcpy(o, digits + 1, nd - 1);
            o += nd - 1;
        }
        *o++ = 'e';
        int ex = e10;
        if (ex < 0) {
            *o++ = '-';
            ex = -ex;
        } else {
            *o++ = '+';
        }
        if (ex < 10)
            *o++ = '0';
        o += put_uint(o, ex);
    } else if (e10 >= 0) { /* e10 + 1 digits before the point */
        int before = e10 + 1;
        memcpy(o, digits, before);
        o += before;
        if (nd > before) {
            *o++ = '.';
            memcpy(o, digits + before, nd - before);
            o += nd - before;
        }
    } else { /* 0.000ddd */
        *o++ = '0';
        *o++ = '.';
        for (int i = 0; i < -e10 - 1; i++)
            *o++ = '0';
        memcpy(o, digits, nd);
        o += nd;
    }
    return (int)(o - out);
}

static int put_d(char *out, double x) {
    if (isnan(x)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
        return -1;
    }
    if (isinf(x)) {
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
        return -1;
    }
    if (fabs(x) < 9.2e18) {
        char *o = out;
        int64_t v = (int64_t)x; /* truncation toward zero, as int(x) */
        if (v < 0) {
            *o++ = '-';
            v = -v;
        }
        o += put_uint(o, v);
        return (int)(o - out);
    }
    /* beyond int64: Python's int and str */
    PyObject *i = PyLong_FromDouble(x);
    if (i == NULL)
        return -1;
    PyObject *s = PyObject_Str(i);
    Py_DECREF(i);
    if (s == NULL)
        return -1;
    Py_ssize_t n;
    const char *c = PyUnicode_AsUTF8AndSize(s, &n);
    if (c == NULL || n > MAX_SLOW) {
        Py_DECREF(s);
        if (c != NULL)
            PyErr_SetString(PyExc_ValueError, "format_rows: a number too long for its format");
        return -1;
    }
    memcpy(out, c, (size_t)n);
    Py_DECREF(s);
    return (int)n;
}

/* "%.6f", "%.7g", "%d": the formats np.savetxt would take, of the three kinds above */
static int parse_format(PyObject *item, Format *f) {
    Py_ssize_t n;
    const char *s = PyUnicode_Check(item) ? PyUnicode_AsUTF8AndSize(item, &n) : NULL;
    if (s == NULL) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "format_rows: each format must be a str");
        return -1;
    }
    if (n == 2 && s[0] == '%' && s[1] == 'd') {
        f->kind = KIND_D;
        f->prec = 0;
        return 0;
    }
    if (n >= 4 && n <= 5 && s[0] == '%' && s[1] == '.' && (s[n - 1] == 'f' || s[n - 1] == 'g')) {
        int prec = 0;
        for (Py_ssize_t i = 2; i < n - 1; i++) {
            if (s[i] < '0' || s[i] > '9')
                goto bad;
            prec = prec * 10 + (s[i] - '0');
        }
        f->kind = s[n - 1] == 'f' ? KIND_F : KIND_G;
        f->prec = prec;
        return 0;
    }
bad:
    PyErr_Format(PyExc_ValueError, "format_rows: format %R is not one of %%.Nf, %%.Ng, %%d", item);
    return -1;
}

static PyObject *format_rows(PyObject *self, PyObject *args) {
    Py_buffer view;
    PyObject *formats;
    if (!PyArg_ParseTuple(args, "y*O:format_rows", &view, &formats))
        return NULL;
    PyObject *result = NULL;
    Format *fmt = NULL;
    char *out = NULL;
    PyObject *seq = PySequence_Fast(formats, "format_rows: formats must be a sequence");
    if (seq == NULL)
        goto done;
    Py_ssize_t ncol = PySequence_Fast_GET_SIZE(seq);
    if (ncol == 0 || view.len % (Py_ssize_t)(8 * ncol) != 0) {
        PyErr_Format(PyExc_ValueError, "format_rows: %zd bytes are not whole rows of %zd float64 columns",
                     view.len, ncol);
        goto done;
    }
    fmt = PyMem_Malloc(sizeof(Format) * (size_t)ncol);
    if (fmt == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t c = 0; c < ncol; c++)
        if (parse_format(PySequence_Fast_GET_ITEM(seq, c), &fmt[c]) < 0)
            goto done;
    Py_ssize_t nrows = view.len / (8 * ncol);
    /* 32 bytes a number covers every fast path; before each number RESERVE bytes are free */
    size_t cap = (size_t)nrows * (size_t)ncol * 32 + 1024, len = 0;
    out = PyMem_Malloc(cap);
    if (out == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const char *base = (const char *)view.buf;
    for (Py_ssize_t r = 0; r < nrows; r++) {
        for (Py_ssize_t c = 0; c < ncol; c++) {
            if (cap - len < RESERVE) {
                size_t ncap = cap * 2;
                char *bigger = PyMem_Realloc(out, ncap);
                if (bigger == NULL) {
                    PyErr_NoMemory();
                    goto done;
                }
                out = bigger;
                cap = ncap;
            }
            double x;
            memcpy(&x, base + 8 * (r * ncol + c), 8); /* the buffer need not be aligned */
            int n;
            switch (fmt[c].kind) {
            case KIND_F: n = put_f(out + len, x, &fmt[c]); break;
            case KIND_G: n = put_g(out + len, x, &fmt[c]); break;
            default: n = put_d(out + len, x); break;
            }
            if (n < 0)
                goto done;
            len += (size_t)n;
            out[len++] = c + 1 < ncol ? ',' : '\n';
        }
    }
    result = PyBytes_FromStringAndSize(out, (Py_ssize_t)len);
done:
    PyMem_Free(out);
    PyMem_Free(fmt);
    Py_XDECREF(seq);
    PyBuffer_Release(&view);
    return result;
}

/* append_row(rows: bytearray, *values): the values as float64 (native byte order) at the end
 * of rows, what rows += struct.pack("%dd" % len(values), *values) does, without the struct's
 * format and the bytes object between: the virtual runner's trace row, every tick (its
 * struct took 2 % of a run).  Floats, ints and bools, as the struct takes them. */
static PyObject *append_row(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs < 1 || !PyByteArray_CheckExact(args[0])) {
        PyErr_SetString(PyExc_TypeError, "append_row(rows: bytearray, *values)");
        return NULL;
    }
    PyObject *rows = args[0];
    Py_ssize_t n = nargs - 1, at = PyByteArray_GET_SIZE(rows);
    double v[64];
    if (n > 64) {
        PyErr_SetString(PyExc_ValueError, "append_row: at most 64 values");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {  /* all converted before rows changes: an error leaves it as it was */
        PyObject *x = args[i + 1];
        if (PyFloat_CheckExact(x)) v[i] = PyFloat_AS_DOUBLE(x);
        else if (PyLong_Check(x) || PyFloat_Check(x)) {
            v[i] = PyFloat_AsDouble(x);
            if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
        } else {
            PyErr_Format(PyExc_TypeError, "append_row: value %zd is a %.100s, not a number", i, Py_TYPE(x)->tp_name);
            return NULL;
        }
    }
    if (PyByteArray_Resize(rows, at + n * (Py_ssize_t)sizeof(double)) < 0) return NULL;
    memcpy(PyByteArray_AS_STRING(rows) + at, v, (size_t)n * sizeof(double));
    Py_RETURN_NONE;
}

static PyMethodDef METHODS[] = {
    {"append_row", (PyCFunction)(void (*)(void))append_row, METH_FASTCALL,
     "append_row(rows: bytearray, *values): the values as float64 at the end of rows"},
    {"format_rows", format_rows, METH_VARARGS,
     "format_rows(data, formats) -> bytes: rows of float64 (one column per format: '%.Nf', "
     "'%.Ng' or '%d') as CSV lines, the bytes np.savetxt(fmt=formats, delimiter=',') writes."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_tracefmt",
                                    "Trace rows as CSV text (common/model/_tracefmt.c).", -1, METHODS};

PyMODINIT_FUNC PyInit__tracefmt(void) { return PyModule_Create(&MODULE); }

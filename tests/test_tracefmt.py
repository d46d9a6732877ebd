"""The trace's CSV formatting in C (common/model/_tracefmt.c) against what it stands for:
Python's ``%`` operator, which np.savetxt applies to every number (PyOS_double_to_string,
correctly rounded, ties to even), over doubles of every kind."""

import math
import struct

import numpy as np
import pytest

from common.experiments.trace import FORMATS, format_rows, format_rows_reference
from common.model import kernels
from conftest import examples

pytestmark = [pytest.mark.unit,
              pytest.mark.skipif(kernels.tracefmt is None, reason="the C formatter was not built here (no C "
                                 "compiler, or TELEOP_PURE_PYTHON): np.savetxt formats the trace")]

FORMS = ("%.6f", "%.7g", "%.9g", "%d", "%.0f", "%.1f", "%.3f", "%.15f", "%.0g", "%.1g", "%.3g", "%.16g", "%.17g")


def _doubles(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([
        rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n),  # every magnitude
        rng.uniform(-50.0, 50.0, n),  # the trace's own range
        np.frombuffer(rng.integers(0, 2 ** 64, n, dtype=np.uint64).tobytes(), dtype=np.float64),  # any bit pattern
        rng.integers(-2 ** 20, 2 ** 20, n) / 2.0 ** rng.integers(0, 12, n),  # dyadic: exact ties of %.Nf
        (rng.integers(1, 10 ** 7, n) + 0.5) * 10.0 ** rng.integers(-12, 4, n),  # near the decimal ties of %g
        10.0 ** rng.uniform(-25, 25, n) * (1 + 2.2e-16 * rng.integers(-3, 4, n)),  # at the decades
        np.nextafter(10.0 ** rng.integers(-20, 20, n).astype(float), rng.choice([-np.inf, np.inf], n)),
    ])


EDGES = [0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 0.5, 1.5, 2.5, -0.5, 1 / 128, 0.0078125,
         9999999.5, 9999999.499999999, 999999.95, 0.00012345675, 1e-5, 9.9999995e-5, 1e16, 1e22, 1e23,
         2.0 ** 53, 2.0 ** 53 + 2, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1e-9, 123456789.0]


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("seed", [0, 1])
def test_every_number_is_what_pythons_percent_makes_of_it(form, seed):
    x = np.concatenate([_doubles(seed, examples(20_000)), EDGES])  # (of each kind; all 20 000 when thorough)
    if form == "%d":  # "%d" % nan raises (below)
        x = x[np.isfinite(x)]
    got = kernels.tracefmt.format_rows(np.ascontiguousarray(x.reshape(-1, 1)), (form,)).decode().split("\n")
    assert got[-1] == ""
    want = [form % v for v in x.tolist()]
    bad = [(v, g, w) for v, g, w in zip(x.tolist(), got[:-1], want) if g != w]
    assert not bad, bad[:5]
    assert len(got) - 1 == len(want)


def test_a_trace_is_byte_for_byte_what_np_savetxt_writes():
    rng = np.random.default_rng(3)
    n = 5000
    rows = rng.standard_normal((n, len(FORMATS))) * 10.0 ** rng.integers(-8, 4, (n, len(FORMATS)))
    for c, f in enumerate(FORMATS):  # the integer columns hold small integers, as a trace's do
        if f == "%d":
            rows[:, c] = rng.integers(-3, 200, n)
    rows[::97, 5] = np.nan
    rows[::89, 7] = -np.inf
    assert format_rows(rows) == format_rows_reference(rows)
    assert format_rows(rows[:0]) == b"" == format_rows_reference(rows[:0])
    view = rows[::2, :]  # not contiguous: the wrapper hands the kernel a contiguous copy
    assert format_rows(view) == format_rows_reference(view)


def test_what_np_savetxt_refuses_is_refused():
    for bad, exc in ((math.nan, ValueError), (math.inf, OverflowError), (-math.inf, OverflowError)):
        with pytest.raises(exc):
            kernels.tracefmt.format_rows(np.array([[bad]]), ("%d",))
        with pytest.raises(exc):
            "%d" % bad
    big = 3.0e19  # beyond 64 bits: Python's int, as "%d" prints it
    assert kernels.tracefmt.format_rows(np.array([[big, -big]]), ("%d", "%d")).decode() == f"{'%d' % big},{'%d' % -big}\n"
    assert kernels.tracefmt.format_rows(np.array([[-0.7, 2.9]]), ("%d", "%d")) == b"0,2\n"  # truncated, as int()


def test_the_longest_numbers_are_whole():
    x = [-1.7976931348623157e308, 1.7976931348623157e308, 5e-324, -2.2250738585072014e-308]
    forms = ("%.99f", "%d", "%.99g", "%.0f")
    rows = np.array([[v] * len(forms) for v in x])
    want = "".join(",".join(f % v for f in forms) + "\n" for v in x)
    assert kernels.tracefmt.format_rows(rows, forms).decode() == want


@pytest.mark.parametrize("formats, data, message", [
    (("%s",), struct.pack("d", 1.0), "is not one of"),
    (("%.6e",), struct.pack("d", 1.0), "is not one of"),
    (("%5.2f",), struct.pack("d", 1.0), "is not one of"),
    (("%.6f", "%.6f"), struct.pack("3d", 1.0, 2.0, 3.0), "not whole rows"),
    ((), b"", "not whole rows"),
])
def test_a_format_or_a_buffer_it_cannot_take_is_a_clear_error(formats, data, message):
    with pytest.raises(ValueError, match=message):
        kernels.tracefmt.format_rows(data, formats)
    with pytest.raises(TypeError):
        kernels.tracefmt.format_rows(struct.pack("d", 1.0), (6,))


def test_the_wrapper_names_a_shape_that_does_not_fit_the_formats():
    with pytest.raises(ValueError, match="3 formats"):
        format_rows(np.zeros((2, 4)), ("%.6f",) * 3)


def test_append_row_writes_the_bytes_of_struct_pack_and_refuses_without_a_change():
    """The virtual runner's per-tick row (append_row) is ``rows += struct.pack("%dd" % n, *values)``
    byte for byte: floats of every kind, ints and bools; a value that is not a number is
    refused (TypeError) before anything is appended, and so is a bytearray's stand-in."""
    from common.experiments.virtual import _append_struct
    values = _doubles(11, 40).tolist()
    rnd = np.random.default_rng(3)
    a, b = bytearray(b"head"), bytearray(b"head")
    for i in range(0, len(values) - 27, 27):
        row = values[i:i + 27]
        row[20], row[21], row[22] = bool(rnd.integers(2)), int(rnd.integers(-5, 5)), True
        kernels.tracefmt.append_row(a, *row)
        _append_struct(b, *row)
        assert a == b
    first = np.frombuffer(bytes(a[4:4 + 8 * 27]), dtype=np.float64)
    assert first[:20].tobytes() == struct.pack("20d", *values[:20]) and 0.0 <= first[20] <= 1.0 and first[22] == 1.0
    before = bytes(a)
    with pytest.raises(TypeError):
        kernels.tracefmt.append_row(a, 1.0, "2.0", 3.0)
    with pytest.raises(TypeError):
        kernels.tracefmt.append_row(bytes(8), 1.0)
    with pytest.raises(ValueError):
        kernels.tracefmt.append_row(a, *([0.0] * 65))
    assert bytes(a) == before
    kernels.tracefmt.append_row(a)  # no values: nothing appended
    assert bytes(a) == before

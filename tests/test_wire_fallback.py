"""Where the compiled datagram decoder gives up (returns None, and the Python reference
decides), it gives up only on what it may: a body outside the plain grammar it reads, never
a datagram a peer's encoder writes.  (tests/test_wire.py holds the two equal where the C
decoder answers; this holds what it hands over.)"""

import pytest
from hypothesis import given, settings, strategies as st

from common.core import wire
from common.core.messages import MasterState, SlaveErrors
from common.core.plausibility import Bounds
from common.core.protocol import Endpoint
from common.model import kernels
from test_wire import mutate, ops, outside_plain_grammar, plain  # the same mutations and grammar as test_wire

pytestmark = pytest.mark.skipif(kernels.wire is None, reason="the compiled decoder was not built here (no C "
                                                                "compiler at install) or TELEOP_PURE_PYTHON is set")


def _datagrams():
    m, s = Endpoint("master"), Endpoint("slave")
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    states = [m.encode_state(MasterState(i, i / 1600, (0.1, 0.5 + i * 1e-3, 0.4), (0.2, -0.1, 0.3),
                                         (1.0, -2.0, 3.0)), i / 1600) for i in range(1, 20)]
    errors = [s.encode_errors(SlaveErrors(i, i / 1600, i, (0.01, -0.02, 0.03), (0.1, 0.2, 0.3),
                                          (1.0, 2.0, 3.0), 0), i / 1600) for i in range(1, 20)]
    return states + errors


DATAGRAMS = _datagrams()
BOUNDS = Bounds()


def test_the_c_decoder_reads_every_datagram_the_encoders_write():
    for d in DATAGRAMS:
        body = d[:-wire.CRC_LEN]
        for bounds in (None, BOUNDS):
            fast = kernels.wire.decode(body, bounds.packed if bounds else None)
            assert fast is not None and fast == wire.decode_reference(body, bounds)
            assert plain(fast) == body


@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(DATAGRAMS), ops)
def test_where_the_c_decoder_gives_up_the_body_is_outside_its_plain_grammar(datagram, mutation):
    body = mutate(datagram[:-wire.CRC_LEN], mutation)
    for bounds in (None, BOUNDS):
        fast = kernels.wire.decode(body, bounds.packed if bounds else None)
        ref = wire.decode_reference(body, bounds)
        if fast is None:
            # the reference decides: a refusal it names, or fields the C decoder could not
            # have read because the body spells them in another msgpack form
            assert outside_plain_grammar(body) and (isinstance(ref, str) or plain(ref) != body), (body.hex(), ref)
        else:
            assert fast == ref

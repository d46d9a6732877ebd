"""The virtual runner drives the daemons' side objects through the wire format."""

import math

from common.experiments.virtual import run_virtual
from common.settings import load_scenario, load_side_config

SHORT = "tests/scenarios/contact_short.yaml"


def _cfgs():
    return load_side_config("config/master.yaml", "master"), load_side_config("config/slave.yaml", "slave")


def test_every_message_of_a_virtual_run_crosses_the_encoder_and_the_decoder():
    seen = {"bytes": 0, "datagrams": 0}

    def counting(way, data, now):
        assert type(data) is bytes  # what a socket hands over, not a message object
        seen["datagrams"] += 1
        seen["bytes"] += len(data)
        return data

    sc = load_scenario(SHORT)
    m, s = _cfgs()
    res = run_virtual(sc, m, s, delay_ms=100.0, tamper=counting)
    n = res.summary["ticks"]
    w = res.summary["wire"]
    # one STATE and one ERRORS a tick, a few HELLOs until the link carries data; 100 ms = 160
    # ticks: the slave answers from tick 160, the master hears it from 320, and what is still
    # in flight at the end is not delivered
    d = 160
    assert 2 * n - 3 * d <= seen["datagrams"] <= 2 * n - 3 * d + 10
    # every datagram delivered went through a decoder: accepted or refused, each one counted
    # (and the handshake's two HELLOs, handed over before t = 0 without the link)
    decoded = w["master_rx_accepted"] + w["master_rx_rejected"] + w["slave_rx_accepted"] + w["slave_rx_rejected"]
    assert decoded == seen["datagrams"] + 2
    assert math.isclose(w["datagrams_per_tick"], seen["datagrams"] / n, abs_tol=1e-3)
    assert w["master_rx_rejected"] == w["slave_rx_rejected"] == 0
    assert w["slave_rx_accepted"] >= n - d and w["master_rx_accepted"] >= n - 2 * d
    assert 150 * seen["datagrams"] < seen["bytes"] < 200 * seen["datagrams"]


def test_a_corrupted_datagram_in_a_virtual_run_is_refused_by_the_same_checks_as_on_the_wire():
    states = {"n": 0}

    def corrupt(way, data, now):
        if way == "master->slave" and len(data) > 100:  # a STATE (a HELLO is short)
            states["n"] += 1
            if states["n"] == 100:  # one STATE with a payload the decoder must refuse: a string where a float goes
                return data[:-9] + b"\xa8" + b"x" * 8
        return data

    m, s = _cfgs()
    res = run_virtual(load_scenario(SHORT), m, s, delay_ms=0.0, tamper=corrupt)
    assert res.summary["wire"]["slave_rx_rejected"] == 1

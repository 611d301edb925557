"""ReceiptClock: simulated time at a message's reception."""

import pytest
from microflu_experiments.receipt_clock import HISTORY, ReceiptClock

MS = 1_000_000


def test_each_message_gets_the_clock_received_before_it():
    c = ReceiptClock(slack_ns=0)
    for k in range(5):                                # /clock k*0.1 s at wall k*10 ms
        c.add(1000 * MS + 10 * k * MS, 100 * k * MS)
    assert c.sim_ns_at(1000 * MS + 25 * MS) == 200 * MS
    assert c.sim_ns_at(1000 * MS + 20 * MS) == 200 * MS      # same instant: already in
    assert c.sim_ns_at(1000 * MS - 1) == 0                   # before any: the first
    assert c.latest_ns == 400 * MS


def test_a_clock_received_just_after_its_sample_still_counts():
    c = ReceiptClock()                                # default slack 1 ms
    c.add(5000 * MS, 0)
    c.add(5100 * MS + 20_000, 100 * MS)               # /clock t=0.1 stamped 20 us late
    assert c.sim_ns_at(5100 * MS) == 100 * MS         # flow_rates t=0.1 stamped first
    assert c.sim_ns_at(5098 * MS) == 0                # 2 ms earlier: the step before


def test_messages_before_the_first_clock_get_its_time_not_zero():
    c = ReceiptClock(slack_ns=0)
    assert c.sim_ns_at(5 * MS) == 0 and c.latest_ns == 0    # nothing known yet
    c.add(10 * MS, 42_000 * MS)                       # joined a simulation at t = 42 s
    assert c.sim_ns_at(5 * MS) == 42_000 * MS


def test_missing_reception_stamps_fall_back_to_the_latest_value():
    c = ReceiptClock()
    c.add(7 * MS, 300 * MS)
    assert c.sim_ns_at(0) == 300 * MS
    c.add(0, 400 * MS)
    assert c.sim_ns_at(8 * MS) == 400 * MS and c.latest_ns == 400 * MS


def test_out_of_order_receptions_keep_the_newest_value():
    c = ReceiptClock(slack_ns=0)
    c.add(10 * MS, 100 * MS)
    c.add(9 * MS, 200 * MS)                           # stamped earlier, arrived later
    assert c.sim_ns_at(11 * MS) == 200 * MS


@pytest.mark.parametrize("n", [HISTORY, 3 * HISTORY + 7])
def test_history_is_bounded_and_older_times_map_to_the_value_before(n):
    c = ReceiptClock(slack_ns=0)
    for k in range(n):
        c.add((k + 1) * MS, k * 100 * MS)
    assert len(c._received) <= 2 * HISTORY
    assert c.sim_ns_at(n * MS) == (n - 1) * 100 * MS
    oldest = n - len(c._received)                     # receptions forgotten
    assert c.sim_ns_at(1) == ((oldest - 1) * 100 * MS if oldest else 0)


def test_negative_slack_is_refused():
    with pytest.raises(ValueError, match="slack_ns must be >= 0, got -1"):
        ReceiptClock(slack_ns=-1)

"""The RTI against independent truth: the merged, sorted event lists of its federates.
Logical times are (integer nanoseconds, phase)."""

import random

import pytest

from cosim.federates.rti import RTI, CausalityError

S = 1_000_000_000  # ns


class Ticker:
    """Federate with a fixed list of event times; logs its grants."""

    def __init__(self, name, times, log):
        self.name, self.times, self.log = name, sorted(times), log

    def next_event_time(self):
        return self.times[0] if self.times else None

    def time_advance_grant(self, time):
        assert self.times.pop(0) == time
        self.log.append((time, self.name))

    def receive(self, message, time):
        raise AssertionError("no messages expected")


def test_grants_are_the_sorted_merge_of_all_requests():
    rng = random.Random(7)
    log = []
    rti = RTI()
    feds = []
    for i in range(5):
        times = {(rng.randrange(1000) * 10_000_000, rng.randrange(3)) for _ in range(50)}  # 10 ms grid: ties
        feds.append(Ticker(f"f{i}", times, log))
        rti.join(feds[-1])
    expected = sorted((t, f.name) for f in feds for t in f.times)  # ties: join order == name order
    rti.run(until=100 * S)
    assert log == expected
    assert all(a[0] <= b[0] for a, b in zip(log, log[1:]))  # grants never decrease


def test_run_until_is_exclusive_and_resumable():
    log = []
    rti = RTI()
    rti.join(Ticker("a", [(0, 0), (S, 0), (2 * S, 0)], log))
    rti.run(until=S)
    assert [t for t, _ in log] == [(0, 0)]
    rti.run(until=5 * S)
    assert [t for t, _ in log] == [(0, 0), (S, 0), (2 * S, 0)]


class Relay:
    """Forwards every message it receives to ``to`` after ``delay`` (zero: same phase)."""

    def __init__(self, name, rti, delay):
        self.name, self.rti, self.delay = name, rti, delay
        self.pending, self.to, self.got = [], None, []

    def next_event_time(self):
        return min(self.pending) if self.pending else None

    def receive(self, message, time):
        self.got.append((time, message))
        self.pending.append(time if self.delay == 0 else (time[0] + self.delay, 0))  # (delay in ns)

    def time_advance_grant(self, time):
        due = [p for p in self.pending if p <= time]
        self.pending = [p for p in self.pending if p > time]
        for _ in due:
            self.rti.send(self.to, "ping", time)


def test_zero_delay_cascade_completes_within_the_instant_and_delayed_one_advances():
    rti = RTI()
    a, b = Relay("a", rti, 0), Relay("b", rti, S // 2)
    ha, hb = rti.join(a), rti.join(b)
    a.to, b.to = hb, ha
    rti.send(ha, "start", (0, 0))
    rti.run(until=2_100_000_000)
    # a relays at once, b after 0.5 s: b receives at 0, 0.5, 1.0, ...; a at 0, 0.5, 1.0, ...
    assert [t for t, _ in b.got] == [(k * S // 2, 0) for k in range(5)]
    assert [t for t, _ in a.got][:3] == [(0, 0), (S // 2, 0), (S, 0)]


def test_a_message_in_the_past_is_refused():
    log = []
    rti = RTI()
    rti.join(Ticker("a", [(S, 0)], log))
    rti.run(until=2 * S)
    with pytest.raises(CausalityError):
        rti.send(0, "late", (S // 2, 0))


def test_a_request_not_after_the_grant_is_refused():
    class Stuck(Ticker):
        def next_event_time(self):
            return (S, 0)

        def time_advance_grant(self, time):
            pass

    rti = RTI()
    rti.join(Stuck("s", [], []))
    with pytest.raises(CausalityError):
        rti.run(until=5 * S)


def test_three_delays_of_a_period_land_on_the_third_instant():
    """A packet relayed three times with 0.1 s each arrives at 0.1 + 0.1 + 0.1, which in
    float seconds is 0.30000000000000004, after the instant at 0.3 s; in integer nanoseconds
    it is the instant, and the tie goes to the federate that joined first."""
    log = []

    class Logged(Relay):
        def time_advance_grant(self, time):
            log.append((time, self.name))
            super().time_advance_grant(time)

    rti = RTI()
    relay = Logged("relay", rti, 100_000_000)
    relay.to = rti.join(relay)  # to itself: a hop every 0.1 s
    rti.join(Ticker("instants", [(k * 100_000_000, 0) for k in range(1, 4)], log))
    rti.send(relay.to, "go", (0, 0))
    rti.run(until=350_000_000)
    assert log[-2:] == [((300_000_000, 0), "relay"), ((300_000_000, 0), "instants")]


@pytest.mark.parametrize("bad", ["request", "message", "until"])
def test_float_seconds_are_refused_as_logical_time(bad):
    """Logical time is integer nanoseconds: a float (seconds, or ns from a float sum) would
    compare an ulp either side of an instant, so it is refused where it enters the RTI."""
    rti = RTI()
    ticker = Ticker("a", [(0.5 if bad == "request" else S // 2, 0)], [])
    rti.join(ticker)
    with pytest.raises(TypeError, match="integer nanoseconds"):
        if bad == "message":
            rti.send(0, "m", (0.25, 0))
        else:
            rti.run(until=S if bad == "request" else 1.0)


def test_lookahead_is_the_next_other_request_in_integer_time():
    """During a grant the lookahead limit is the smallest other request, inclusive when the
    granted federate would win the tie (it joined first and the other is at phase 0 or later)."""
    seen = []

    class Ahead(Ticker):
        def time_advance_grant(self, time):
            super().time_advance_grant(time)
            seen.append(rti.lookahead())

    rti = RTI()
    rti.join(Ahead("net", [(0, 0), (S, 1)], []))
    rti.join(Ticker("loop", [(S // 2, 0), (S, 0)], []))
    rti.run(until=3 * S)
    # at 0: the loop's 0.5 s, which the first joined wins at phase 0; at (1 s, 1): nothing left
    # but the end of the run, exclusive
    assert seen == [(S // 2, True), (3 * S, False)]
    assert all(type(limit) is int for limit, _ in seen)

"""The RTI against independent truth: the merged, sorted event lists of its federates."""

import random

import pytest

from cosim.federates.rti import RTI, CausalityError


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
        times = {(round(rng.uniform(0, 10), 2), rng.randrange(3)) for _ in range(50)}
        feds.append(Ticker(f"f{i}", times, log))
        rti.join(feds[-1])
    expected = sorted((t, f.name) for f in feds for t in f.times)  # ties: join order == name order
    rti.run(until=100)
    assert log == expected
    assert all(a[0] <= b[0] for a, b in zip(log, log[1:]))  # grants never decrease


def test_run_until_is_exclusive_and_resumable():
    log = []
    rti = RTI()
    rti.join(Ticker("a", [(0.0, 0), (1.0, 0), (2.0, 0)], log))
    rti.run(until=1.0)
    assert [t for t, _ in log] == [(0.0, 0)]
    rti.run(until=5.0)
    assert [t for t, _ in log] == [(0.0, 0), (1.0, 0), (2.0, 0)]


class Relay:
    """Forwards every message it receives to ``to`` after ``delay`` (zero: same phase)."""

    def __init__(self, name, rti, delay):
        self.name, self.rti, self.delay = name, rti, delay
        self.pending, self.to, self.got = [], None, []

    def next_event_time(self):
        return min(self.pending) if self.pending else None

    def receive(self, message, time):
        self.got.append((time, message))
        self.pending.append(time if self.delay == 0 else (time[0] + self.delay, 0))

    def time_advance_grant(self, time):
        due = [p for p in self.pending if p <= time]
        self.pending = [p for p in self.pending if p > time]
        for _ in due:
            self.rti.send(self.to, "ping", time)


def test_zero_delay_cascade_completes_within_the_instant_and_delayed_one_advances():
    rti = RTI()
    a, b = Relay("a", rti, 0.0), Relay("b", rti, 0.5)
    ha, hb = rti.join(a), rti.join(b)
    a.to, b.to = hb, ha
    rti.send(ha, "start", (0.0, 0))
    rti.run(until=2.1)
    # a relays at once, b after 0.5 s: b receives at 0, 0.5, 1.0, ...; a at 0, 0.5, 1.0, ...
    assert [t for t, _ in b.got] == [(0.0, 0), (0.5, 0), (1.0, 0), (1.5, 0), (2.0, 0)]
    assert [t for t, _ in a.got][:3] == [(0.0, 0), (0.5, 0), (1.0, 0)]


def test_a_message_in_the_past_is_refused():
    log = []
    rti = RTI()
    rti.join(Ticker("a", [(1.0, 0)], log))
    rti.run(until=2.0)
    with pytest.raises(CausalityError):
        rti.send(0, "late", (0.5, 0))


def test_a_request_not_after_the_grant_is_refused():
    class Stuck(Ticker):
        def next_event_time(self):
            return (1.0, 0)

        def time_advance_grant(self, time):
            pass

    rti = RTI()
    rti.join(Stuck("s", [], []))
    with pytest.raises(CausalityError):
        rti.run(until=5.0)

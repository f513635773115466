"""MAC ``dcf``: the IEEE 802.11 distributed coordination function, as ns-2's Mac/802_11 models it.

One DCF entity (:class:`Station`) per node serves the node's outgoing links in the order
their packets arrived (ns-2's single interface queue per node; drop-tail per link), one
packet at a time, with basic access (DATA–ACK) or, for MAC frames longer than
``rts_threshold`` bytes, RTS–CTS–DATA–ACK. Sources: IEEE Std 802.11-2016 §10.3 (DCF) and
ns-2.35 ``mac/mac-802_11.cc``, ``mac/mac-timers.cc``; constants from :mod:`network.phy80211`.

Channel (protocol model)
    A frame from s occupies [t0, t1] at s and [t0 + δ, t1 + δ] at every node within the
    carrier-sense range of s (``topology.hears``), δ = distance / c. Those nodes sense the
    medium busy then (physical carrier sense). A node r *decodes* the frame iff r is within
    the transmission range of s, r is not transmitting during it, and no other frame that r
    senses overlaps it at r (any overlap destroys both: no capture; with ``capture``, r keeps
    a decodable frame whose preamble it had detected before the others began arriving and
    loses those). A decoded DATA frame
    can still be lost to the link's loss model (``link.loss.lost()``, drawn once per attempt
    that would otherwise succeed); the receiver then treats it as a frame received in error.

Carrier sense and deferral
    The medium is busy at a node while it senses a frame, while it transmits, and until its
    NAV expires (virtual carrier sense: the Duration field of every decoded frame not
    addressed to the node — DATA: SIFS + ACK, RTS: SIFS + CTS + SIFS + DATA + SIFS + ACK,
    CTS: SIFS + DATA + SIFS + ACK; §10.3.2.4). A node that sensed a frame it could not
    decode defers EIFS = SIFS + ACK + DIFS from the end of that frame instead of DIFS, until
    it next decodes a frame correctly (§10.3.2.3.7) — with ``capture``, only a frame whose
    preamble it detected (the PHY indicated a reception that then failed): frames that
    overlap from their first 4 µs, a frame that arrives while another is on the air or while
    the node transmits, and a frame from beyond the transmission range are energy to it, and
    DIFS follows them (ns-3's PHY; the standard's PHY-RXSTART). A node that *sent* a frame and got no
    ACK (or CTS) also defers EIFS from the end of its frame — the same instant as the nodes
    that saw the collision, so colliders and bystanders resume together (Bianchi's
    T_c = DATA + δ + EIFS). ACK and CTS go SIFS after the frame they answer, without
    carrier sense; a CTS only if the addressee's NAV is clear and it is not in an exchange
    of its own.

Access and backoff (§10.3.4)
    A packet that reaches a station with no backoff pending is sent at once if the medium
    has been idle for DIFS (or EIFS, see above); if the medium is idle but not yet that long,
    it is sent when it has been, unless the medium turns busy first. Otherwise the station
    draws a backoff counter uniform{0 … CW} and counts it down one slot per whole slot of
    idle medium after DIFS/EIFS; a slot in which the medium turns busy does not count (the
    counter freezes: ns-2's BackoffTimer::pause rounds the idle time down to whole slots, and
    §10.3.4.3) and the countdown resumes after the medium has been idle DIFS/EIFS again. The
    frame is sent when the counter reaches 0. Sensing is not instantaneous: a frame reaches
    a node δ after it starts, so stations whose backoff ends at the same slot boundary both
    transmit and collide (co-located nodes, δ = 0, too: equal times keep their order).
    After every packet, delivered or dropped, CW is reset to CWmin and a new backoff is drawn
    (post-backoff), whether or not another packet waits. A packet forwarded by a node reached
    its MAC when the DATA that brought it ended — the medium was busy (that frame, then the
    node's own ACK) — so it always goes through the backoff procedure.

Retries (ns-2 Mac802_11::RetransmitDATA / RetransmitRTS, §10.3.4.4)
    No ACK by the ACK timeout (``ack_timeout`` after the DATA ends; default SIFS + ACK + slot)
    is a failure: CW ← min(2(CW + 1) − 1, CWmax) and the packet is retried after a new
    backoff. The short retry count (frames sent without RTS, and RTS frames) and the long
    retry count (DATA sent after a CTS) count failures; when a count reaches its limit the
    packet is dropped — with ``short_retry_limit = 7`` a packet is sent **at most 7 times**
    (1 attempt + 6 retries), ns-2's ``if (++rcount >= thresh) drop`` and the standard's
    dot11ShortRetryLimit ("maximum number of transmission attempts"). The drop reason is
    ``CHANNEL_LOSS`` if the last failure was a channel loss, else ``RETRY_LIMIT``. A CTS
    resets the short count, not CW (ns-2 recvCTS).

Delivery
    ``network.hop_done`` is called when the sender decodes the ACK (DATA end + δ + SIFS +
    ACK + δ after the attempt started); the next hop gets the packet then. A receiver that
    decoded the DATA but whose ACKs were all lost does not forward it: the packet counts as
    dropped (the sender's view — 802.11's duplicate filter would forward it once).

Deliberate differences from ns-2.35
    Immediate access on an idle medium (ns-2.35 backs off every arrival: ``immediate_access
    = False``); EIFS replaces DIFS (ns-2.35 sets a NAV of EIFS and then waits DIFS more); a
    failed sender resumes EIFS after its frame (ns-2: DIFS after its timeout, DATA + SIFS +
    ACK + 4 µs — almost the same instant); the protocol model instead of SINR thresholds, so
    no capture (ns-2: CPThresh_ 10 dB); RTS/CTS off by default (ns-2's RTSThreshold_ is 0).

Not modelled: capture, SINR and rate adaptation, fragmentation, broadcast, beacons and power
save, the NAV reset of §10.3.2.4 (an RTS-set NAV lasts its whole Duration), PHY processing
delays (aRxTxTurnaroundTime, aCCATime: transmissions start exactly at slot boundaries).

Implementation: every frame is registered once, when it starts (a SIFS response when the
frame it answers ends), with all the nodes that sense it — pausing their backoff, recording
overlaps — and has one end event at its addressee; counting stations sit in one backoff
calendar (a heap) behind a single simulator event, so a busy medium costs no event work.
"""

from __future__ import annotations

from collections import deque
from heapq import heappop, heappush
from itertools import count
from typing import Iterable

from .events import Event, Simulator
from .links import CHANNEL_LOSS, LINK_DOWN, RETRY_LIMIT, Link, Packet
from .phy80211 import (ACK_BYTES, BASIC_RATE, CTS_BYTES, CW_MAX, CW_MIN, DATA_RATE, LONG_RETRY_LIMIT,
                       MAC_HEADER_BYTES, PLCP_HEADER_BITS, PLCP_RATE, PREAMBLE_BITS, PREAMBLE_DETECTION, RTS_BYTES,
                       SHORT_RETRY_LIMIT, SIFS, SLOT)
from .topology import propagation_delay

# station phases
IDLE, CONTEND, WAIT_CTS, WAIT_DATA, WAIT_ACK = range(5)
# frame kinds
DATA, ACK, RTS, CTS = range(4)
FRAME_NAMES = ("DATA", "ACK", "RTS", "CTS")

EPS = 1e-9        # [s] times closer than this are equal (float rounding of sums of airtimes)
_BLOCK = 4096     # backoff draws per numpy call
INF = float("inf")


class Station:
    """The DCF entity of one node: its packet in service, backoff, and view of the medium."""

    __slots__ = (
        "index", "name", "neighbours", "delay", "arrivals",
        # the packet in service
        "packet", "link", "dest", "use_rts", "phase", "cw", "short_count", "long_count", "lost", "attempt_end",
        # backoff: remaining slots (-1: none pending), drawn (False: zero-backoff access attempt)
        "backoff", "drawn", "counting", "count_start", "expiry", "token",
        # medium as this node sees it
        "busy_until", "nav", "eifs_until", "rx", "tx_start", "tx_end",
        # cca_time: the medium as it was before a frame this node does not sense yet
        "unsensed_until", "busy_before",
        # network.faults: its radio is off; routing gave up on the link of its packet in service
        "down", "abandon",
    )

    def __init__(self, index: int, name: str, cw: int) -> None:
        self.index, self.name = index, name
        self.neighbours: tuple = ()          # ((station, δ, decodable), …) of the nodes that sense this one
        self.delay: list[float] = []         # δ to every node, by index
        self.arrivals: deque[Link] = deque()  # links in the order their queued packets arrived
        self.packet: Packet | None = None
        self.link: Link | None = None
        self.dest: Station | None = None
        self.use_rts = False
        self.phase = IDLE
        self.cw = cw
        self.short_count = self.long_count = 0
        self.lost = False                    # the last attempt failed by channel loss (not collision)
        self.attempt_end = 0.0               # end of the last DATA or RTS sent
        self.backoff = -1
        self.drawn = True
        self.counting = False
        self.count_start = self.expiry = 0.0
        self.token = -1                      # seq of its live entry in the DCF's backoff calendar (-1: none)
        self.busy_until = 0.0                # medium busy here until (sensed frames, own frames, NAV)
        self.nav = 0.0
        self.eifs_until = 0.0                # defer at least until (EIFS after a frame not decoded)
        # frames sensed here, not yet ended: [sender, decodable so far, start, end, a failure of it
        # means EIFS here (with capture: only if its preamble was detected)]
        self.rx: list[list] = []
        self.tx_start = self.tx_end = -1.0   # own latest frame
        self.unsensed_until = -1.0           # a frame arrived idle at a; until a + cca_time it looks idle here
        self.busy_before = 0.0               # busy_until before that frame
        self.down = False
        self.abandon = False

    def __repr__(self) -> str:
        return f"Station({self.name})"


class DCF:
    """IEEE 802.11 DCF over a :class:`~network.simulator.Network` (see the module docstring).

    Options (defaults are ns-2's Mac/802_11): ``cw_min`` 31, ``cw_max`` 1023,
    ``short_retry_limit`` 7 and ``long_retry_limit`` 4 (maximum transmissions of a frame, see
    the module docstring), ``rts_threshold`` None (never RTS; else RTS/CTS for MAC frames —
    header + payload — longer than this many bytes), ``data_rate`` 2 Mbit/s, ``basic_rate``
    1 Mbit/s (ACK, RTS, CTS), ``slot`` 20 µs, ``sifs`` 10 µs (DIFS = SIFS + 2 slots),
    ``ack_timeout`` / ``cts_timeout`` (after the DATA / RTS ends; default SIFS + ACK / CTS +
    slot), ``immediate_access`` (True: the standard's access on an idle medium; False: every
    packet reaching an idle station is backed off, as ns-2.35 does with bugFix_timer_),
    ``cca_time`` (0: a frame is sensed the instant it arrives; :data:`network.phy80211.CCA_TIME`
    = 15 µs: only that long after, so stations deciding to send within it of each other's
    start collide — an access on an idle medium, or a backoff ending, before the frame is
    sensed still transmits), ``capture`` (False: any overlap destroys both frames, ns-2's
    equal-power case; True: a receiver that had detected a decodable frame's preamble —
    :data:`network.phy80211.PREAMBLE_DETECTION` after it began arriving — keeps it and loses
    the later frames, as ns-3's DSSS reception does at equal power, and defers EIFS only
    after a frame whose preamble it detected), ``trace`` (False; True keeps every frame in :attr:`frames`: (start, end, kind, src, dst,
    decoded by dst, NAV duration)).

    Counters: :attr:`successes` (ACKed DATA), :attr:`collisions` (failed DATA/RTS attempts
    not due to channel loss, per sender), :attr:`channel_losses`, :attr:`drops`,
    :attr:`attempts` (DATA frames sent), :attr:`rts_sent`, :attr:`airtime` (total airtime of
    all frames), :meth:`airtime_fraction`.
    """

    per_node_fifo = True  # one interface queue per node: a packet's service starts when its node is free

    def __init__(self, network, *, cw_min: int = CW_MIN, cw_max: int = CW_MAX,
                 short_retry_limit: int = SHORT_RETRY_LIMIT, long_retry_limit: int = LONG_RETRY_LIMIT,
                 rts_threshold: int | None = None, data_rate: float = DATA_RATE, basic_rate: float = BASIC_RATE,
                 slot: float = SLOT, sifs: float = SIFS, ack_timeout: float | None = None,
                 cts_timeout: float | None = None, immediate_access: bool = True, cca_time: float = 0.0,
                 capture: bool = False, trace: bool = False) -> None:
        if cw_min < 0 or cw_max < cw_min:
            raise ValueError(f"need 0 <= cw_min <= cw_max, got cw_min={cw_min}, cw_max={cw_max}")
        if short_retry_limit < 0 or long_retry_limit < 0:
            raise ValueError("retry limits must be >= 0")
        if data_rate <= 0 or basic_rate <= 0 or slot <= 0 or sifs < 0:
            raise ValueError("rates and slot must be > 0, sifs >= 0")
        self.net = network
        self.sim: Simulator = network.sim
        self.cw_min, self.cw_max = cw_min, cw_max
        self.short_retry_limit, self.long_retry_limit = short_retry_limit, long_retry_limit
        self.rts_threshold = rts_threshold
        self.immediate_access = immediate_access
        if cca_time < 0 or cca_time >= slot:
            raise ValueError(f"need 0 <= cca_time < slot, got {cca_time}")
        self.cca_time = cca_time
        self.capture = capture
        self.data_rate, self.basic_rate = data_rate, basic_rate
        self.slot, self.sifs = slot, sifs
        self.difs = sifs + 2 * slot
        self.plcp = (PREAMBLE_BITS + PLCP_HEADER_BITS) / PLCP_RATE
        self.ack_air = self.plcp + 8 * ACK_BYTES / basic_rate
        self.rts_air = self.plcp + 8 * RTS_BYTES / basic_rate
        self.cts_air = self.plcp + 8 * CTS_BYTES / basic_rate
        self.eifs = sifs + self.ack_air + self.difs
        self.ack_timeout = sifs + self.ack_air + slot if ack_timeout is None else ack_timeout
        self.cts_timeout = sifs + self.cts_air + slot if cts_timeout is None else cts_timeout
        self._data_air: dict[int, float] = {}
        self.trace = trace
        self.frames: list[tuple] = []   # (start, end, kind, src, dst, decoded by dst, NAV duration) if trace

        self.successes = self.collisions = self.channel_losses = self.drops = 0
        self.attempts = self.rts_sent = 0
        self.airtime = 0.0
        self._air_total = 0.0           # length of the union of on-air intervals merged so far
        self._air_end = 0.0
        self._air_pending: list[tuple[float, float]] = []   # frames registered before they start
        self._data_nav = sifs + self.ack_air                # Duration field of a DATA frame

        # backoff calendar: (expiry, seq, station) for every counting station, one sim event for
        # the earliest; an entry is live while its seq is the station's token — a pause just
        # invalidates it, so a busy medium costs no heap work
        self._calendar: list[tuple] = []
        self._seq = count()
        self._wake: Event | None = None
        self._wake_at = INF

        # all randomness from a child of the network's generator, drawn in blocks
        self._rng = network.rng.spawn(1)[0]
        self._u: list[float] = []
        self._ui = _BLOCK

        self.stations = [Station(i, name, cw_min) for i, name in enumerate(network.topology.nodes)]
        self._by_node = {s.name: s for s in self.stations}
        self.topology_changed()

    def topology_changed(self) -> None:
        """Who hears whom, from the network's topology now and the nodes that are down (their
        radio off: they sense and decode nothing; receptions under way are lost)."""
        topo, down = self.net.topology, self.net.down
        dist = topo.distance
        for s in self.stations:
            i = s.index
            s.delay = [propagation_delay(float(dist[i, j])) for j in range(len(self.stations))]
            s.neighbours = tuple((self.stations[j], s.delay[j], bool(dist[i, j] <= topo.tx_range))
                                 for j in sorted(topo.hears[i]) if self.stations[j].name not in down)
            if s.name in down and not s.down:
                for e in s.rx:
                    e[1] = False
            s.down = s.name in down

    def drop_queued(self, link: Link, reason: str) -> None:
        """Routing gave up on ``link``: its queued packets are dropped; one in service is given
        up before its next attempt (an exchange under way ends first)."""
        s = self._by_node[link.src]
        now = self.sim.now
        while len(link.queue):
            self.net.queue_dropped(link, link.queue.pop(now), reason)
        if link in s.arrivals:
            s.arrivals = deque(l for l in s.arrivals if l is not link)
        if s.link is link:
            s.abandon = True
            if s.phase == CONTEND:
                self._give_up(s, reason)

    def set_data_rate(self, rate: float) -> None:
        self.data_rate = rate
        self._data_air.clear()

    def _give_up(self, s: Station, reason: str) -> None:
        """Drop the packet in service (its node is down, or its link) and go on with the next."""
        if s.counting:
            self._pause(s, self.sim.now)
        link, packet = s.link, s.packet
        s.abandon = False
        self.drops += 1
        self._done(s)
        self.net.hop_dropped(link, packet, reason)
        if s.phase == CONTEND and not s.counting:
            self._resume(s)
        self._rearm()

    # ------------------------------------------------------------------ MAC interface

    def enqueued(self, link: Link) -> None:
        """A packet was appended to ``link.queue``: serve it now if the station is free."""
        s = self._by_node[link.src]
        s.arrivals.append(link)
        if s.packet is None:
            if s.phase == IDLE:
                packet = self._take(s)
                self._access(s, packet.hop > 0)
                self._rearm()
            elif s.phase == CONTEND:   # a post-backoff is running: the packet waits for it
                self._take(s)

    def in_service(self) -> Iterable[Packet]:
        return [s.packet for s in self.stations if s.packet is not None]

    def airtime_fraction(self, duration: float | None = None) -> float:
        """Fraction of [0, duration] during which at least one frame was on the air somewhere.

        The union of all frames' transmission intervals (at their senders, propagation not
        added), over ``duration`` (default: now). For one collision domain this is the
        fraction of time the channel was busy; frames still on the air count up to ``duration``.
        """
        duration = self.sim.now if duration is None else duration
        if duration <= 0:
            return 0.0
        total, air_end = self._air_total, self._air_end
        for start, end in sorted(self._air_pending):
            if start >= air_end:
                total += end - start
                air_end = end
            elif end > air_end:
                total += end - air_end
                air_end = end
        total -= max(0.0, air_end - duration)
        return max(0.0, total) / duration

    def data_airtime(self, payload_bytes: int) -> float:
        """Airtime of a DATA frame: PLCP preamble + header, then MAC header + payload at the data rate."""
        t = self._data_air.get(payload_bytes)
        if t is None:
            t = self._data_air[payload_bytes] = self.plcp + 8 * (MAC_HEADER_BYTES + payload_bytes) / self.data_rate
        return t

    # ------------------------------------------------------------------ packets in and out of service

    def _take(self, s: Station) -> Packet:
        """Pop the oldest packet of the station's links into service (ns-2's one IFQ per node)."""
        link = s.arrivals.popleft()
        s.packet = packet = link.queue.pop(self.sim.now)
        s.link = link
        s.dest = self._by_node[link.dst]
        s.short_count = s.long_count = 0
        s.use_rts = self.rts_threshold is not None and MAC_HEADER_BYTES + packet.size > self.rts_threshold
        return packet

    def _done(self, s: Station) -> None:
        """The packet left service (delivered or dropped): reset CW, post-backoff, next packet."""
        s.packet = s.link = s.dest = None
        s.cw = self.cw_min
        s.backoff = self._draw(self.cw_min)
        s.drawn = True
        s.phase = CONTEND
        if s.arrivals:
            self._take(s)

    def _draw(self, cw: int) -> int:
        """Backoff counter uniform on {0 … cw}."""
        i = self._ui
        if i == _BLOCK:
            self._u = self._rng.random(_BLOCK).tolist()
            i = 0
        self._ui = i + 1
        return int(self._u[i] * (cw + 1))

    # ------------------------------------------------------------------ access and backoff

    def _access(self, s: Station, forwarded: bool) -> None:
        """A packet reached a station with no backoff pending (§10.3.4.2).

        A ``forwarded`` packet reached this node's MAC at the end of the DATA frame that
        brought it — the medium was busy then (that frame, then this node's ACK), so it goes
        through the backoff procedure; it is handed over here only after the ACK.
        """
        now = self.sim.now
        busy = s.busy_before if now < s.unsensed_until else s.busy_until  # a frame not yet sensed (cca_time)
        ready = busy + self.difs
        if s.eifs_until > ready:
            ready = s.eifs_until
        free = self.immediate_access and not forwarded
        if ready <= now and free:     # idle for DIFS (EIFS) already: send at once
            self._send(s)
            return
        s.phase = CONTEND
        if busy <= now and free:      # idle, not yet for DIFS: send then, unless it turns busy
            s.backoff, s.drawn = 0, False
        else:                         # busy (or ns-2 mode): backoff procedure
            s.backoff, s.drawn = self._draw(s.cw), True
            if not self.immediate_access and s.busy_until < now:
                s.busy_until = now    # ns-2.35 BackoffTimer::start(cw, idle, DIFS): DIFS counts from now
        self._resume(s)

    def _resume(self, s: Station) -> None:
        """Count the backoff down from the end of DIFS/EIFS after the medium's known busy time."""
        start = s.busy_until + self.difs
        if s.eifs_until > start:
            start = s.eifs_until
        now = self.sim.now
        if start < now:
            start = now
        s.count_start = start
        s.expiry = expiry = start + s.backoff * self.slot
        s.counting = True
        s.token = seq = next(self._seq)
        heappush(self._calendar, (expiry, seq, s))

    def _rearm(self) -> None:
        """Keep one simulator event at the earliest live backoff expiry (call after resuming)."""
        calendar = self._calendar
        while calendar:
            t, seq, s = calendar[0]
            if seq == s.token:
                if t != self._wake_at:
                    if self._wake is not None:
                        self._wake.cancel()
                    self._wake = self.sim.schedule(t, self._on_wake)
                    self._wake_at = t
                return
            heappop(calendar)   # paused since
        if self._wake is not None:
            self._wake.cancel()
            self._wake, self._wake_at = None, INF

    def _on_wake(self) -> None:
        """Backoffs ending now: those stations transmit (in the order they resumed)."""
        self._wake, self._wake_at = None, INF
        calendar, now = self._calendar, self.sim.now
        while calendar:
            t, seq, s = calendar[0]
            if seq != s.token:
                heappop(calendar)   # paused since
            elif t > now:
                break
            else:
                heappop(calendar)
                s.counting = False
                s.token = -1
                s.backoff = -1
                if s.packet is None:
                    s.phase = IDLE    # post-backoff over with nothing to send
                else:
                    self._send(s)
        self._rearm()

    def _pause(self, s: Station, at: float) -> None:
        """The medium turns busy at ``at`` (here): freeze the counter at the whole idle slots elapsed."""
        s.token = -1   # its calendar entry is void
        s.counting = False
        elapsed = at - s.count_start
        if elapsed > 0.0:
            k = int((elapsed + EPS) / self.slot)
            if k:
                s.backoff = s.backoff - k if s.backoff > k else 0
        if not s.drawn:   # a zero-backoff access found the medium busy: backoff procedure
            s.backoff, s.drawn = self._draw(s.cw), True

    # ------------------------------------------------------------------ sending

    def _send(self, s: Station) -> None:
        """Start an attempt: RTS, or the DATA frame itself."""
        if s.down or s.abandon:
            self._give_up(s, LINK_DOWN)
            return
        if s.use_rts:
            now = self.sim.now
            s.phase = WAIT_CTS
            s.attempt_end = now + self.rts_air
            self.rts_sent += 1
            sifs = self.sifs
            packet: Packet = s.packet  # type: ignore[assignment]  # (in service: set)
            dest: Station = s.dest  # type: ignore[assignment]
            nav = sifs + self.cts_air + sifs + self.data_airtime(packet.size) + sifs + self.ack_air
            self._transmit(s, RTS, dest, now, self.rts_air, nav)
        else:
            self._send_data(s)

    def _send_data(self, s: Station) -> None:
        now = self.sim.now
        link: Link = s.link  # type: ignore[assignment]  # (in service: set)
        packet: Packet = s.packet  # type: ignore[assignment]
        dest: Station = s.dest  # type: ignore[assignment]
        air = self._data_air.get(packet.size)
        if air is None:
            air = self.data_airtime(packet.size)
        s.phase = WAIT_ACK
        s.attempt_end = now + air
        link.attempts += 1
        link.busy_time += air
        self.attempts += 1
        if self.net.on_event is not None:
            self.net.transmitting(link, packet)
        self._transmit(s, DATA, dest, now, air, self._data_nav)

    def _transmit(self, s: Station, kind: int, to: Station, start: float, air: float, nav: float) -> None:
        """Put a frame on the air over [start, start + air]: carrier sense and reception state of every
        node that senses s, then its end at the addressee (start may be in the future: a SIFS response)."""
        end = start + air
        s.tx_start = start
        s.tx_end = end
        if end > s.busy_until:
            s.busy_until = end
        for e in s.rx:                    # a half-duplex radio loses what it receives while it sends
            if e[3] > start and e[2] < end:
                e[1] = False
                if self.capture:
                    e[4] = False          # (ns-3: a reception cut by a transmission ends as no error)
        if s.counting and s.expiry > start + EPS:
            self._pause(s, start)
        cca, capture = self.cca_time, self.capture
        for j, d, decodable in s.neighbours:
            a = start + d
            if cca:
                if j.busy_until <= a and a + cca > j.unsensed_until:  # arrives on an idle medium: sensed at a + cca
                    j.busy_before, j.unsensed_until = j.busy_until, a + cca
                a_sensed = a + cca
            else:
                a_sensed = a
            if j.counting and j.expiry > a_sensed + EPS:   # a backoff ending before the frame is sensed still fires
                self._pause(j, a_sensed)
            b = end + d
            ok = decodable and not (j.tx_end > a and j.tx_start < b)
            # with capture, j detects the preamble only of a decodable frame that reaches it alone
            # and not while it transmits: of two overlapping frames the later one never, the
            # earlier one unless the later arrives within PREAMBLE_DETECTION of it
            detected = not capture or (decodable and not (j.tx_end > a and j.tx_start <= a))
            rx = j.rx
            for e in rx:                  # any overlap at j destroys both frames there (no capture)
                if e[3] > a and e[2] < b:
                    if capture:
                        if e[2] <= a:     # this one arrives on a busy medium
                            detected = False
                            if a < e[2] + PREAMBLE_DETECTION:
                                e[4] = False
                        else:             # e (a SIFS response registered ahead) arrives during this one
                            e[4] = False
                            if e[2] < a + PREAMBLE_DETECTION:
                                detected = False
                    if capture and e[1] and e[2] + PREAMBLE_DETECTION <= a:
                        ok = False        # ... or, with capture, j keeps a frame it had locked on
                    else:
                        e[1] = ok = False
            rx.append([s, ok, a, b, detected])
            if b > j.busy_until:
                j.busy_until = b
        self.airtime += air
        sim = self.sim
        if start > sim.now:
            self._air_pending.append((start, end))
        else:
            if self._air_pending:
                self._merge_pending(start)
            air_end = self._air_end
            if start >= air_end:
                self._air_total += air
                self._air_end = end
            elif end > air_end:
                self._air_total += end - air_end
                self._air_end = end
        sim.call_at(end + s.delay[to.index], self._frame_end, s, kind, to, start, end, nav, s.neighbours)

    def _merge_pending(self, upto: float) -> None:
        pending = self._air_pending
        keep = []
        for start, end in (sorted(pending) if len(pending) > 1 else pending):
            if start > upto:
                keep.append((start, end))
            elif start >= self._air_end:
                self._air_total += end - start
                self._air_end = end
            elif end > self._air_end:
                self._air_total += end - self._air_end
                self._air_end = end
        self._air_pending = keep

    # ------------------------------------------------------------------ receiving

    def _frame_end(self, s: Station, kind: int, to: Station, start: float, end: float, nav: float,
                   neighbours: tuple) -> None:
        """The frame from s has ended at its addressee: receptions, NAV/EIFS, the protocol's
        answer. ``neighbours``: those that sensed it when it started (a node may move or go down)."""
        to_ok = False
        for j, d, decodable in neighbours:
            rx = j.rx
            e = rx[0]
            if e[0] is s:
                del rx[0]
            else:                         # overlapping frames: find this one
                for k, e in enumerate(rx):
                    if e[0] is s:
                        del rx[k]
                        break
            if j.down:
                continue
            if e[1]:
                j.eifs_until = 0.0
                if j is to:
                    to_ok = True
                elif nav:
                    t = end + d + nav
                    if t > j.nav:
                        j.nav = t
                        if t > j.busy_until:
                            j.busy_until = t
                            if j.counting:      # resumed early (sub-µs corner): restart after the NAV
                                self._pause(j, self.sim.now)
            elif e[4]:                    # a frame j detected but could not decode: EIFS
                t = end + d + self.eifs
                if t > j.eifs_until:
                    j.eifs_until = t
                    if j.counting:
                        self._pause(j, self.sim.now)
        if self.trace:
            self.frames.append((start, end, FRAME_NAMES[kind], s.name, to.name, to_ok, nav))
        if kind == DATA:
            self._data_end(s, to, to_ok, end)
        elif kind == ACK:
            if to.phase == WAIT_ACK and to.dest is s:
                if to_ok:
                    self._success(to)
                else:
                    self._fail_at(to, to.attempt_end + self.ack_timeout, False)
        elif kind == RTS:
            self._rts_end(s, to, to_ok)
        elif to.phase == WAIT_CTS and to.dest is s:   # CTS
            if to_ok:
                to.short_count = 0            # the RTS got through (ns-2 recvCTS; CW is kept)
                to.phase = WAIT_DATA
                self.sim.after(self.sifs, self._data_after_cts, to)
            else:
                self._fail_at(to, to.attempt_end + self.cts_timeout, False)
        # the medium is (or will be) idle again for those who sensed this frame: resume their backoff
        for j, d, decodable in neighbours:
            if j.phase == CONTEND and not j.counting:
                self._resume(j)
        if s.phase == CONTEND and not s.counting:
            self._resume(s)
        self._rearm()

    def _data_end(self, s: Station, r: Station, ok: bool, end: float) -> None:
        if ok:
            link: Link = s.link  # type: ignore[assignment]  # (in service: set)
            if link.loss.lost():
                self.channel_losses += 1
                t = end + s.delay[r.index] + self.eifs   # the receiver got it with errors
                if t > r.eifs_until:
                    r.eifs_until = t
                self._fail_at(s, end + self.ack_timeout, True)
                return
            t_ack = self.sim.now + self.sifs
            if r.tx_end <= t_ack:
                self._transmit(r, ACK, s, t_ack, self.ack_air, 0.0)   # SIFS later, without carrier sense
                return
        self._fail_at(s, end + self.ack_timeout, False)

    def _rts_end(self, s: Station, r: Station, ok: bool) -> None:
        now = self.sim.now
        t_cts = now + self.sifs
        # the addressee answers if its NAV is clear and it is not inside an exchange of its own (ns-2 recvRTS)
        if ok and r.nav <= now and r.phase not in (WAIT_CTS, WAIT_DATA, WAIT_ACK) and r.tx_end <= t_cts:
            packet: Packet = s.packet  # type: ignore[assignment]  # (in service: set)
            nav = self.sifs + self.data_airtime(packet.size) + self.sifs + self.ack_air
            self._transmit(r, CTS, s, t_cts, self.cts_air, nav)
        else:
            self._fail_at(s, s.attempt_end + self.cts_timeout, False)

    def _data_after_cts(self, s: Station) -> None:
        self._send_data(s)
        self._rearm()    # drop the wake-up of backoffs this DATA just paused

    # ------------------------------------------------------------------ outcomes

    def _success(self, s: Station) -> None:
        link, packet = s.link, s.packet
        self.successes += 1
        self._done(s)
        self.net.hop_done(link, packet)

    def _fail_at(self, s: Station, t: float, lost: bool) -> None:
        s.lost = lost
        self.sim.schedule(t, self._attempt_failed, s)

    def _attempt_failed(self, s: Station) -> None:
        """ACK (or CTS) timeout: retry with a doubled contention window, or drop at the retry limit."""
        if s.phase == WAIT_CTS or not s.use_rts:
            s.short_count += 1
            failures, limit = s.short_count, self.short_retry_limit
        else:
            s.long_count += 1
            failures, limit = s.long_count, self.long_retry_limit
        if not s.lost:
            self.collisions += 1
        t = s.attempt_end + self.eifs     # resume with the nodes that saw the failed frame
        if t > s.eifs_until:
            s.eifs_until = t
        packet: Packet = s.packet  # type: ignore[assignment]  # (in service: set)
        if failures >= limit:
            link = s.link
            self.drops += 1
            self._done(s)
            self.net.hop_dropped(link, packet, CHANNEL_LOSS if s.lost else RETRY_LIMIT)
        else:
            packet.retries += 1
            cw = 2 * s.cw + 1
            s.cw = cw if cw < self.cw_max else self.cw_max
            s.backoff = self._draw(s.cw)
            s.drawn = True
            s.phase = CONTEND
        if s.phase == CONTEND and not s.counting:
            self._resume(s)
        self._rearm()

"""The cross-layer algorithm online: double prices, adaptive sampling, delay-bound tuning.

Runs inside the co-simulation as a distributed protocol (paper Sec. V-B2, Fig. 6). Every
``update_period`` each entity updates from what it can observe itself or read in the
headers of the packets it handles — no entity reads another's state:

- **link l, at its interface queue**, over the last ``window`` s (≥ 1 s): its arrival rate
  y_l (packets offered, the ones a full queue dropped too), its service capacity
  ĉ_l = L·delivered / MAC service time (head of line → ACK, or → drop: the rate the MAC
  gives it while it has a packet, whatever the MAC); the delay prices μ_f the sources
  stamped into the headers (λ_l = Σ_{f∈F(l)} μ_f); its margin σ_l = φ'^{-1}(−ν_l/λ_l)
  (eq. 33, φ profiled online by default); its congestion price ν_l ← ν_l·r_l^β
  (:class:`RelativeStep`: the dual gradient of eq. 27 taken in log ν, relative to the
  capacity the constraint counts) on its constraint's ratio r_l: sharing a channel
  (``neighbour_prices``), the neighbourhood's time share r_l = Σ_{k∈N[l]} y_k/c_k +
  σ_l/c_l, c_k the model's capacity of link k on the network as it is
  (:meth:`CrossLayerFederate._price_link`); otherwise its own r_l = (y_l + σ_l)/ĉ_l. What
  it stamps into a frame's header *as the frame goes through* (not at enqueue) is
  ν_l·r_l^{1/2}, a proportional term beside the integral
  (PI AQM) — and, sharing a channel (``adaptation.neighbour_prices``), the sum of those of
  its conflict neighbourhood N[l]: every link keeps the price of the channel around it and
  a hop pays for every neighbourhood it belongs to (clique prices, Xue, Li & Nahrstedt
  2006), so the flows that jam a link (hidden terminals) pay for it. The max-weight MAC
  schedules on the same neighbourhood sum of the ν_k (eq. 31 with clique prices).
- **flow f, at its destination**: its delay statistic d_f over the last ``window`` s (the
  95th percentile by default, ``adaptation.delay_statistic``), a lost packet — a gap in the
  sequence numbers — counting as a delay beyond any bound; stamped with the time it was
  measured and echoed in the reverse flow's headers.
- **flow f, at its source**: each echoed measurement once (by its time stamp):
  μ_f ← μ_f·(d_f/D_f)^γ, the same relative step (its gain growing up to 8× while the
  violation keeps its sign and d_f/D_f is not near 1; upwards at most (e^{1/4})^γ: past a
  knee d_f jumps to seconds);
  μ_f at most the price at which eq. 33 would give its own link all of its capacity as
  margin (anti-windup); μ_f and D_f go into the header of its packets.
- **loop h, at its controller**: κ_h = the sensor path price read from the last sensor
  packet + the control path price: its first hop's ν now (the controller's own link) and
  the rest echoed by the plant; rate z_h = U_h'^{-1}(κ_h) (eq. 32), T_h = L / z_h.
- **outer loop (Table I)**: a loop with ``delay_requirement: optimal`` takes one step of the
  adjustment once its inner loop has settled — at least ``outer_period`` s after the last
  step, and the mean T_h of the last ``settle_window`` s within ±``settle_band`` of the
  window before, or T_h moving away from D_h (settling cannot flip the sign the step
  needs) — starting from the W^l bound D^l of the model (``adaptation.capacity``), the step
  halved at each decrease (at least ε/2; a decrease at least half the gap), and D_h kept once
  0 ≤ T_h − D_h ≤ ε until T_h moves away from it or the network changes.

Start (``adaptation.start``): ``model`` — every ν_l at the model's price scale ν0 and μ_f at
the model's scale μ0_f; ``cold`` — prices consistent with the initial sampling periods, each
loop's κ_h = U_h'(z_h(0)) spread over its links, μ_f = 0; ``start_scale`` multiplies them.

The echo through the reverse flow is modelled by :class:`cosim.federates.network_federate.Flow`
fields (``price_at_dst``, ``price_echoed``, ``violation_echoed``, ``violation_echo_time``)
that the packet federate fills when packets are delivered, exactly when the headers would
carry them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cosim.adaptation.double_price import margin_from_prices, rate_from_price
from cosim.adaptation.network_model import link_attempts, link_capacities
from cosim.adaptation.optimization import ProfiledDelay, QueueDelay, network_model
from cosim.adaptation.price_steps import RelativeStep
from cosim.analysis.settling import settle_time
from cosim.federates.rti import Time
from cosim.federates.series import DecimatedSeries
from network.clock import to_ns
from network.conflict import link_order

# a delay price whose violation keeps its sign speeds up to this many times γ: above a MAC's
# knee the delay barely depends on the rate (DCF's aligned bursts: p95 ≈ 12 ms from T = 13
# to 50 ms), so the slack that lets μ_f fall is small
MU_GAIN = 8.0
# ... and counts a violation d_f/D_f at most e^0.25 upwards: past a knee the delay jumps to
# seconds, so the up-steps would otherwise dwarf the down-steps, and T_h would saw-tooth
MU_UP = 0.25
# ... and its gain grows only while d_f/D_f is more than e^±0.1 from 1: about the answer the
# quantile of a 1-s window is noisy (collision chains lift it for a window at a time), and a
# gain grown on that noise kicked T_h by 5-10 % (DCF single hop, measured)
MU_NEAR = 0.1
PROPORTIONAL = 0.5  # exponent of a link's proportional price term
# Table I (:meth:`CrossLayerFederate._table_one_step`): the answer is kept while T_h stays
# within this fraction of D_h (beyond ε) ...
FOUND_BAND = 0.04
TABLE_ONE_GAP = 0.5  # ... and a decrease closes at least this part of the gap D_h − T_h

TRACE_LINK_SCHEMA = {
    "title": "cosim.LinkPrice",
    "description": "A link's cross-layer state after an update",
    "type": "object",
    "properties": {
        "t": {"type": "number"}, "link": {"type": "string"},
        "nu": {"type": "number", "description": "congestion price ν_l (its integral part)"},
        "sigma": {"type": "number", "description": "virtual link capacity margin σ_l [bit/s]"},
        "y": {"type": "number", "description": "arrival rate [bit/s]"},
        "c_hat": {"type": "number", "description": "service capacity L·delivered / MAC service time [bit/s]"},
        "lam": {"type": "number", "description": "λ_l = Σ_{f∈F(l)} μ_f, from the headers"},
    },
    "required": ["t", "link", "nu", "sigma", "y", "c_hat", "lam"],
}
TRACE_LOOP_SCHEMA = {
    "title": "cosim.LoopRate",
    "description": "A loop's cross-layer state after an update (null: not finite, e.g. the delay of a lost packet)",
    "type": "object",
    "properties": {
        "t": {"type": "number"}, "loop": {"type": "string"},
        "kappa": {"type": ["number", "null"], "description": "κ_h, the sum of prices on its two flows"},
        "rate": {"type": ["number", "null"], "description": "z_h [bit/s]"},
        "T": {"type": ["number", "null"], "description": "sampling time T_h [s]"},
        "D": {"type": ["number", "null"], "description": "delay requirement D_h [s]"},
        "mu_sensor": {"type": ["number", "null"]}, "mu_control": {"type": ["number", "null"]},
        "delay_sensor": {"type": ["number", "null"], "description": "d_f of the sensor flow at its destination [s]"},
        "delay_control": {"type": ["number", "null"], "description": "d_f of the control flow at its destination [s]"},
        "violation_sensor": {"type": ["number", "null"], "description": "the violation of D_h the sensor flow's source integrated"},
        "violation_control": {"type": ["number", "null"], "description": "the same for the control flow"},
    },
    "required": ["t", "loop", "kappa", "rate", "T", "D", "mu_sensor", "mu_control", "delay_sensor", "delay_control",
                 "violation_sensor", "violation_control"],
}
LINK_FORMAT = b'{"t":%r,"link":"%s","nu":%r,"sigma":%r,"y":%r,"c_hat":%r,"lam":%r}'
LOOP_FORMAT = (b'{"t":%r,"loop":"%s","kappa":%s,"rate":%s,"T":%s,"D":%s,"mu_sensor":%s,"mu_control":%s,"delay_sensor":%s,'
               b'"delay_control":%s,"violation_sensor":%s,"violation_control":%s}')


def _attempts(link) -> int:
    """DATA frames the link has sent (the Python network's Link, or ns-3's from its glue)."""
    a = getattr(link, "attempts", None)
    return a if a is not None else link.stats.attempts


def _json_number(x: float) -> bytes:
    """x as JSON: null where it is not finite (a lost packet's delay counts as beyond any bound)."""
    return repr(x).encode() if math.isfinite(x) else b"null"


class AdaptiveSampling:
    """The ``adaptive`` sampling policy: T_h = L / z_h, z_h from the loop's price (eq. 32).

    T_h moves towards L / z_h by at most a factor ``slew`` per update: with all prices still
    zero at the start, U'^{-1}(0) is the largest rate, and jumping there at once would flood
    the queues before the first price could react.
    """

    def __init__(self, period: float, min_period: float, max_period: float, slew: float = 1.25) -> None:
        self.period = period
        self.min_period, self.max_period = min_period, max_period
        self.slew = slew

    def set_rate(self, rate: float, packet_bits: float) -> None:
        T = packet_bits / rate if rate > 0 else self.max_period
        T = min(self.period * self.slew, max(self.period / self.slew, T))
        self.period = min(self.max_period, max(self.min_period, T))

    def next_period(self, t: float, k: int) -> float:
        return self.period


@dataclass
class LinkState:
    link: object
    phi: object = None  # the link delay model φ_l(σ)
    c_model: float = 0.0  # the model's capacity of this link at the start
    c: float = 0.0  # ... and on the network as it is now (network.events): what its time share counts
    attempts_ref: float = 1.0  # DATA attempts per packet c counts (network_model.link_attempts) ...
    attempts: float = 1.0  # ... and those it took, over the window
    nu: float = 0.0
    nu_unit: float = 0.0  # the smallest price step's scale: the link's start price
    sigma: float = 0.0
    c_hat: float = 0.0
    y: float = 0.0
    lam: float = 0.0
    counters: tuple = (0, 0, 0.0, 0.0, 0)  # sent, delivered, service time, t, attempts at the last update
    window: deque = field(default_factory=deque)  # per update: Δ of the counters
    stepper: object = None  # RelativeStep of ν_l
    stamp: float = 0.0  # the price it stamps into headers
    delay_samples: int = 0     # link.stats.delivered and .delay_sum at the last update
    delay_sum: float = 0.0


@dataclass
class LoopState:
    index: int
    name: str
    utility: object
    policy: AdaptiveSampling
    sensor: object
    control: object
    D: float
    tune: bool  # Table I on this loop's D_h
    step: float
    m: int = 1
    found: bool = False  # Table I met 0 ≤ T_h − D_h ≤ ε: D_h kept while T_h stays near it
    mu: dict = field(default_factory=lambda: {"sensor": 0.0, "control": 0.0})
    echo_used: dict = field(default_factory=lambda: {"sensor": -1.0, "control": -1.0})  # time stamps integrated
    steppers: dict = field(default_factory=dict)  # RelativeStep of μ_f per flow
    kappa: float = 0.0
    rate: float = 0.0
    recent: deque = field(default_factory=deque)  # (t, T_h) since the last Table I step, for the outer loop
    last_step: float = 0.0
    history: DecimatedSeries = field(default_factory=lambda: DecimatedSeries(("t", "T", "D")))  # at each update


class CrossLayerFederate:
    """The algorithm's clock: one federate whose grants are the update instants."""

    name = "cross_layer"

    def __init__(self, experiment, network_federate, loops: list[LoopState], utilities: list, trace=None,
                 model=None) -> None:
        from cosim.adaptation.double_price import price_scale

        a = experiment.adaptation
        self.params = a
        self._spec = experiment.network
        self.net = network_federate.network
        self.network_federate = network_federate
        self.bits = 8 * experiment.network.packet_size
        self.loops = loops
        self.flows = network_federate.flows
        # what the destinations echo as the flow's delay d_f: a quantile ("should not exceed
        # one sampling time", per packet) or the mean of eq. 21
        network_federate.delay_quantile = None if a.delay_statistic == "mean" else float(a.delay_statistic)
        self.model = model = model if model is not None else network_model(experiment)
        self.window = max(1, round(a.window / a.update_period))  # updates the estimators average over
        used = {link: i for i, link in enumerate(model.links)}
        self.links = [LinkState(l, c_model=float(model.capacity[used[(l.src, l.dst)]]), phi=model.phi[used[(l.src, l.dst)]])
                      for l in self.net.link_list if (l.src, l.dst) in used]
        ref = dict(zip(link_order(model.conflict), link_attempts(self._spec, model.conflict)))
        for s in self.links:
            s.attempts_ref = s.attempts = float(ref.get((s.link.src, s.link.dst), 1.0))
            if a.delay_model == "profiled":  # φ_l fitted online to this link's (σ, delay) measurements
                s.phi = ProfiledDelay(float(self.bits))
            elif s.phi is None:
                s.phi = QueueDelay(float(self.bits))
            s.c_hat = s.c = s.c_model
            s.stepper = RelativeStep(a.beta)
        for lp in loops:
            lp.steppers = {"sensor": RelativeStep(a.gamma, MU_GAIN, MU_UP, MU_NEAR),
                          "control": RelativeStep(a.gamma, MU_GAIN, MU_UP, MU_NEAR)}
        self._by_link = {s.link: s for s in self.links}
        self._utilities, self._model_summary = utilities, None
        self.nu0 = price_scale(model, utilities)
        self._start_prices(experiment, utilities)
        self._neighbours = None
        self._network_seen = self._network_now()  # the topology and which links are up, to see them change
        if a.neighbour_prices in ("on", "auto"):
            nb = model.conflict
            index = {(s.link.src, s.link.dst): i for i, s in enumerate(self.links)}
            self._neighbours = [[index[n] for n in nb.neighbors((s.link.src, s.link.dst)) if n in index] for s in self.links]
            self._stamp_neighbour_prices()
        # NOTES: without a floor on σ the iteration diverges (μ = 0 at the start → σ → 0)
        self.sigma_min = self.bits / (10 * max(lp.D for lp in loops))
        self._update = to_ns(a.update_period)  # [ns]: updates at exactly k·update_period
        self._next: Time = (self._update, 0)
        self.trace = trace
        if trace is not None:
            self._link_channel = trace.channel("/adaptation/links", TRACE_LINK_SCHEMA)
            self._loop_channel = trace.channel("/adaptation/loops", TRACE_LOOP_SCHEMA)

    def _start_prices(self, experiment, utilities) -> None:
        """The prices at t = 0, × ``start_scale``.

        ν_l(0): the model's price scale ν0 (``start: model``), or, ``cold``, prices
        consistent with the initial sampling periods — each loop's κ_h = U_h'(z_h(0))
        spread evenly over its links (a link shared by loops takes their mean). μ_f(0): the
        delay price at which eq. 33 gives each hop the margin whose modelled delay is the
        even split of D_f over the path, σ = φ^{-1}(D_f/|L(f)|) (:func:`double_price.step_sizes`'
        μ0_f), for the mean ν_l(0) on the path shared by the flows of each link.
        """
        a = experiment.adaptation
        by_link = {s.link: s for s in self.links}
        if a.start == "model":
            start = {id(s): self.nu0 for s in self.links}
        else:
            shares: dict[int, list[float]] = {id(s): [] for s in self.links}
            for lp in self.loops:
                route = list(lp.sensor.net_flow.route) + list(lp.control.net_flow.route)
                kappa = float(lp.utility.dU(self.bits / lp.policy.period))
                for link in route:
                    shares[id(by_link[link])].append(kappa / len(route))
            start = {k: (float(np.mean(v)) if v else self.nu0) for k, v in shares.items()}
        for s in self.links:
            s.nu = s.nu_unit = s.stamp = s.link.price = s.link.nu = start[id(s)] * a.start_scale
        for lp in self.loops:
            for name, flow in (("sensor", lp.sensor), ("control", lp.control)):
                route = [by_link[l] for l in flow.net_flow.route]
                phi = route[0].phi
                slope = abs(float(phi.dphi(phi.inv(lp.D / len(route)))))
                nu = float(np.mean([s.nu / max(1, self._flows_on(s)) for s in route]))
                lp.mu[name] = nu / slope if a.start == "model" else 0.0
                flow.mu = lp.mu[name]

    def _flows_on(self, s: LinkState) -> int:
        return sum(1 for lp in self.loops for f in (lp.sensor, lp.control) if s.link in f.net_flow.route)

    def _stamp_neighbour_prices(self) -> None:
        # over a contention MAC every link l keeps the price of its conflict neighbourhood
        # N[l] (the channel it shares) and a hop stamps the sum of the prices of every
        # neighbourhood it belongs to, Σ_{k∈N[l]} ν_k — the clique prices of wireless NUM
        # (Xue, Li & Nahrstedt 2006): the flows that jam a congested link (hidden
        # terminals) pay for it too, and a link in more collision domains pays for each
        stamps, nu = [s.stamp for s in self.links], [s.nu for s in self.links]
        for s, nb in zip(self.links, self._neighbours):
            s.link.price = s.stamp + sum(stamps[j] for j in nb)
            # max-weight schedules on the price of the channel around the link too (eq. 31
            # with clique prices): a link's own ν_l is an arbitrary share of it — a single hop's
            # six links price one constraint — and scheduling on that share starved whichever
            # link held the least (loop 1 through a loss burst: error 0.136 against 0.071)
            s.link.nu = s.nu + sum(nu[j] for j in nb)

    # ---------------------------------------------------------------- federate protocol

    def next_event_time(self) -> Time:
        return self._next

    def receive(self, message, time: Time) -> None:
        raise RuntimeError("the cross-layer federate takes no messages")

    def _state(self, link, t: float) -> LinkState:
        """The state of ``link``; a link that a rerouting (network.events) brought into a route
        starts at the model's price scale, with the mean capacity of the model's links, its
        counters from now."""
        s = self._by_link.get(link)
        if s is None:
            a = self.params
            c = float(np.mean([x.c_model for x in self.links]))
            s = LinkState(link, c_model=c, c=c, c_hat=c, stepper=RelativeStep(a.beta),
                          phi=ProfiledDelay(float(self.bits)) if a.delay_model == "profiled" else QueueDelay(float(self.bits)),
                          counters=(link.stats.sent, link.stats.delivered, link.service_time, t, _attempts(link)))
            s.nu = s.nu_unit = s.stamp = link.price = link.nu = self.nu0 * a.start_scale
            s.delay_samples, s.delay_sum = link.stats.delivered, link.stats.delay_sum
            self.links.append(s)
            self._by_link[link] = s
            if self._neighbours is not None:
                self._neighbours.append([])
        return s

    def _network_now(self) -> tuple:
        return (id(getattr(self.net, "topology", None)), tuple(getattr(s.link, "up", True) for s in self.links),
                self._data_rate())

    def _data_rate(self):
        """The MAC's data rate now (None on ns-3, whose rate steps leave the capacities)."""
        return getattr(getattr(self.net, "mac", None), "data_rate", None)  # (a rate step: network.events)

    def _conflicts_now(self, topology) -> None:
        """Each link's conflict neighbourhood and capacity c_l on the network as it is now (a
        node moved, went down or came up, the rate stepped: network.events), under the model's
        interference model and capacity kind; links that are down have none and are in none."""
        from network.conflict import conflict_graph

        up = [i for i, s in enumerate(self.links) if getattr(s.link, "up", True)]
        keys = [(self.links[i].link.src, self.links[i].link.dst) for i in up]
        g = conflict_graph(keys, topology.positions, topology.cs_range, model=self.model.interference)
        index = dict(zip(keys, up))
        self._neighbours = [[] for _ in self.links]
        for key, i in index.items():
            self._neighbours[i] = sorted(index[n] for n in g.neighbors(key) if n in index)
        if keys:
            rate = self._data_rate()
            spec = self._spec if rate is None else self._spec.model_copy(update={"capacity": rate})
            kind = self.model.capacity_kind
            for key, c, a in zip(link_order(g), link_capacities(spec, g, kind), link_attempts(spec, g)):
                self.links[index[key]].c, self.links[index[key]].attempts_ref = float(c), float(a)

    def time_advance_grant(self, time: Time) -> None:
        t = time[0] / 1e9
        self.network_federate.measure_delays(t, self.params.window)
        changed = False
        for flow in self.flows:  # routes change when the network does (network.events)
            for link in flow.net_flow.route:
                if link not in self._by_link:
                    self._state(link, t)
                    changed = True
        if self._neighbours is not None and (changed or self._network_now() != self._network_seen):
            self._network_seen = self._network_now()
            self._conflicts_now(self.net.topology)
            self._restart_table_one()
        for state in self.links:
            self._measure_link(state, t)
        # each link's share of channel time, y_k / c_k, once per update (every neighbourhood sums them)
        shares = [s.y / self._carried(s) for s in self.links] if self._neighbours is not None else None
        for i, state in enumerate(self.links):
            if state.window:  # (a link just brought into a route has measured nothing yet)
                self._price_link(i, t, shares)
        if self._neighbours is not None:
            self._stamp_neighbour_prices()
        for loop in self.loops:
            self._update_loop(loop, t)
        tuned = [loop for loop in self.loops if loop.tune and self._settled(loop, t)]
        for loop in tuned:
            self._table_one_step(loop, t)
        if tuned:
            self.sigma_min = self.bits / (10 * max(lp.D for lp in self.loops))
        self._next = (time[0] + self._update, 0)

    # ---------------------------------------------------------------- the entities

    @staticmethod
    def _carried(s: LinkState) -> float:
        """c_l less what its channel takes: scaled by the attempts per packet c_l counts over
        those the link took, where it took more (max-weight through a 50 % loss burst: 2.0
        against 1; :func:`cosim.adaptation.network_model.link_attempts`)."""
        return s.c * min(1.0, s.attempts_ref / s.attempts) if s.attempts > 0 else s.c

    def _capacity(self, s: LinkState) -> float:
        """What link l's load and margin are measured against: its neighbourhood's c_l when
        it keeps the time-share constraint (sharing a channel), its own ĉ_l otherwise."""
        return s.c if self._neighbours is not None else s.c_hat

    def _measure_link(self, s: LinkState, t: float) -> None:
        """A link's estimators over the last ``window`` s.

        y_l: packets offered to its queue (the dropped ones too: a full queue is congestion);
        ĉ_l = L · delivered / MAC service time (head of line → ACK, or → drop: the rate the
        MAC gives this link while it has a packet; a packet the MAC gave up on cost service
        time and delivered nothing); φ_l's profile; λ_l from the headers.
        """
        link = s.link
        if t <= s.counters[3]:
            return  # (a link just brought into a route: nothing measured yet)
        now = (link.stats.sent, link.stats.delivered, link.service_time, t, _attempts(link))
        s.window.append(tuple(x - y for x, y in zip(now, s.counters)))
        s.counters = now
        if len(s.window) > self.window:
            s.window.popleft()
        sent, served, service, span, attempts = (sum(col) for col in zip(*s.window))
        s.y = sent * self.bits / span
        if attempts:
            s.attempts = attempts / max(served, 0.5)
        if service > 0:
            s.c_hat = max(served, 0.5) * self.bits / service  # (none delivered: at most half a packet)
        if hasattr(s.phi, "add"):  # profile φ: the margin the link had, and the delay it gave
            stats = link.stats   # the mean delay since the last update, from running counters
            if stats.delivered > s.delay_samples and s.c_hat > s.y:
                s.phi.add(s.c_hat - s.y, (stats.delay_sum - s.delay_sum) / (stats.delivered - s.delay_samples))
            s.delay_samples, s.delay_sum = stats.delivered, stats.delay_sum
        # λ_l = Σ_{f∈F(l)} μ_f from the delay prices in the headers (eq. 33)
        s.lam = sum(link.mu_seen.values())

    def _price_link(self, i: int, t: float, shares: list[float] | None) -> None:
        """ν_l's step on its constraint's demand/supply ratio, relative to its own size
        (:class:`RelativeStep`: from any start the price moves by a factor per update).

        Sharing a channel (neighbour prices on), the constraint is the time share of l's
        conflict neighbourhood N[l], Σ_{k∈N[l]} y_k/c_k + σ_l/c_l ≤ 1 (Λ's clique constraint,
        with the neighbourhood for the clique: Xue, Li & Nahrstedt 2006), c_k the model's
        capacity of link k on the network as it is (``adaptation.capacity``; calibrated: what
        the MAC carries saturated), less what the channel takes (:meth:`_carried`). The load
        is smooth in the rates — the per-link ĉ_l under contention is not: it counts the
        waiting for the neighbours, swings with who wins the channel, and rings about a MAC's
        knee; where N[l] is not a clique the constraint is conservative (it implies every
        clique's). Measured: the multi-hop grid settles in 37-41 s on max-weight (on the
        links' own constraints its T_h, 9.3-11.5 ms, never settled); on DCF, where hidden
        terminals make N[l] no clique and Bianchi's c_l optimistic for it, the grid's middle
        loop loses 1.4-1.9 % cold from 50 ms (seeds 1-3) against 3.3 % on its own
        (y_l + σ_l)/ĉ_l, which at low load reads an idle channel and let the rates run into
        the hidden terminals. Not sharing a channel: the link's own (y_l + σ_l)/ĉ_l.
        """
        s = self.links[i]
        cap = self._capacity(s)
        if shares is not None:
            load = shares[i] + sum(shares[j] for j in self._neighbours[i])
        else:
            load = s.y / s.c_hat
        s.sigma = margin_from_prices(s.phi, s.nu, s.lam, self.sigma_min, cap)
        ratio = load + s.sigma / cap
        s.nu = s.stepper(s.nu, ratio, s.nu_unit)
        # what the link stamps: ν_l and a proportional term on the same ratio (a PI price, as
        # PI AQM, Hollot et al. 2002): the integral alone, behind the estimators' window, rings
        # around a MAC's knee
        s.stamp = s.nu * min(max(ratio, 1.0 / math.e), math.e) ** PROPORTIONAL
        link = s.link
        link.price, link.nu = s.stamp, s.nu
        if self.trace is not None:
            self.trace.write(self._link_channel, t, LINK_FORMAT % (t, link.name.encode(), s.nu, s.sigma, s.y, s.c_hat, s.lam))

    def _update_loop(self, lp: LoopState, t: float) -> None:
        sensor, control = lp.sensor, lp.control
        for name, flow in (("sensor", sensor), ("control", control)):
            flow.requirement = lp.D
            stamp = flow.violation_echo_time
            if flow.violation_echoed is not None and stamp > lp.echo_used[name]:
                # a new measurement from the destination (each echo is integrated once); the
                # step relative to μ_f, or to its scale when μ_f ≈ 0: the μ at which eq. 33
                # gives the source's own link all of its capacity as margin — and no more than that
                # (anti-windup: beyond it μ_f buys no margin)
                lp.echo_used[name] = stamp
                if not flow.net_flow.route:
                    continue  # no route now (network.events): nothing to price
                first = self._by_link[flow.net_flow.route[0]]
                unit = first.link.price / abs(float(first.phi.dphi(self._capacity(first))))  # (the price it stamps: > 0)
                lp.mu[name] = min(unit, lp.steppers[name](lp.mu[name], flow.violation_echoed, unit))
            flow.mu = lp.mu[name]
        # κ_h: the sensor path price read at the controller + the control path price: its
        # first hop's (the controller's own link, now) and the rest echoed by the plant
        own = control.net_flow.route[0].price if control.net_flow.route else 0.0
        lp.kappa = (sensor.price_at_dst or 0.0) + own + (control.price_echoed or 0.0)
        u = lp.utility
        lp.rate = rate_from_price(u, lp.kappa, getattr(u, "z_min", 0.0), getattr(u, "z_max", math.inf))
        lp.policy.set_rate(lp.rate, self.bits)
        lp.recent.append((t, lp.policy.period))
        lp.history.add(t, lp.policy.period, lp.D)
        if self.trace is not None:
            values = (lp.kappa, lp.rate, lp.policy.period, lp.D, lp.mu["sensor"], lp.mu["control"], sensor.delay_at_dst or 0.0,
                      control.delay_at_dst or 0.0, sensor.violation_echoed or 0.0, control.violation_echoed or 0.0)
            self.trace.write(self._loop_channel, t, LOOP_FORMAT % (t, lp.name.encode(), *map(_json_number, values)))

    def _settled(self, lp: LoopState, t: float) -> bool:
        """Table I may take its next step: at least ``outer_period`` s since the last one,
        and the inner loop settled — the mean T_h over the last ``settle_window`` s within
        ±``settle_band`` of the mean over the window before (no trend left; noise averages
        out) — or moving away from D_h, so that settling cannot change the sign of
        T_h − D_h that the step needs (a D_h below what the network can give winds the
        delay price up and T_h with it; waiting for that to settle would wait for ever)."""
        a = self.params
        recent, w = lp.recent, a.settle_window
        while recent and recent[0][0] <= t - 2 * w + 1e-9:
            recent.popleft()
        if t - lp.last_step < max(a.outer_period, 2 * w) - 1e-9:
            return False
        new = [x for s, x in recent if s > t - w + 1e-9]
        old = [x for s, x in recent if s <= t - w + 1e-9]
        if not new or not old:
            return False
        m1, m0 = sum(new) / len(new), sum(old) / len(old)
        if abs(m1 - m0) <= a.settle_band * m0:
            return True
        return (m1 > m0 and m1 - lp.D > a.epsilon) or (m1 < m0 and m1 < lp.D)

    def _table_one_step(self, lp: LoopState, t: float) -> None:
        """One step of Table I on D_h, from the mean sampling time over the settle window.

        The step is a_h/2^(m−1), halved at each decrease and at least ε/2; a decrease closes
        at least half the gap D_h − T_h (from a start far above the answer, D_h 18 → 13 ms
        took 40 s at the halved steps). An increase relaxes the requirement and stays at the
        halved step: raised by half the gap at once (30 ms on the grid over ns-3) μ_f
        collapses, and the rates overshoot the knee into queue-full losses. Once
        0 ≤ T_h − D_h ≤ ε (optimal) D_h is kept while T_h stays within ``FOUND_BAND`` of it:
        the paper's a_h/m, or any step taken on a measured T_h whose noise is wider than ε,
        dithers D_h about the answer for minutes and each step kicks T_h. The search starts
        again where T_h moves away, from the full step where it moved more than a quarter or
        the network changed (:meth:`_restart_table_one`)."""
        eps = self.params.epsilon
        T = float(np.mean([x for s, x in lp.recent if s > t - self.params.settle_window + 1e-9]))
        if lp.found:
            if -FOUND_BAND * lp.D <= T - lp.D <= eps + FOUND_BAND * lp.D:
                return
            lp.found = False
            if abs(T - lp.D) > 0.25 * lp.D:
                self._restart_table_one([lp])  # the loop's network is another one now
        lp.last_step = t
        if 0 <= T - lp.D <= eps:
            lp.found = True  # optimal: 0 ≤ T_h − D_h ≤ ε
            return
        step = max(lp.step / 2 ** (lp.m - 1), eps / 2)
        if lp.D < T - eps:
            lp.D += step
        elif lp.D > T:
            lp.D -= max(step, TABLE_ONE_GAP * (lp.D - T))
            lp.m += 1

    def _restart_table_one(self, loops=None) -> None:
        for lp in self.loops if loops is None else loops:
            lp.m, lp.found = 1, False

    def summary(self) -> dict:
        from cosim.adaptation.delay_tuning import model_summary

        if self._model_summary is None:  # which network the model describes, and its optimum of W
            self._model_summary = model_summary(self.model, self._utilities, table_one=False)
        return {
            "start": self.params.start, "start_scale": self.params.start_scale, "model": self._model_summary,
            "links": [{"name": s.link.name, "nu": s.nu, "sigma": s.sigma, "c_hat": s.c_hat, "y": s.y} for s in self.links if s.link.stats.sent],
            "loops": {lp.name: {"kappa": lp.kappa, "rate": lp.rate, "sampling_time": lp.policy.period,
                                "delay_requirement": lp.D, "settle_time": settle_time(lp.history.column("t"), lp.history.column("T"))} for lp in self.loops},
        }

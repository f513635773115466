"""The cross-layer algorithm online: double prices, adaptive sampling, delay-bound tuning.

Runs inside the co-simulation as a distributed protocol (paper Sec. V-B2, Fig. 6). Every
``update_period`` each entity updates from what it can observe itself or read in the
headers of the packets it handles — no entity reads another's state:

- **link l, at its interface queue**: measures its arrival rate y_l, the service rate it
  gets while backlogged ĉ_l (what the MAC's schedule gives it), reads the delay prices μ_f
  stamped by the flows' sources into the headers (λ_l = Σ_{f∈F(l)} μ_f), and sets
  its margin σ_l = φ'^{-1}(−ν_l / λ_l) (eq. 33) and its congestion price
  ν_l ← [ν_l + β (y_l + σ_l − ĉ_l)]⁺. Its ν_l is
  added to the header of every packet it queues, and the max-weight MAC schedules on it
  (eq. 31, ``maxweight.weights: price``). Over DCF a hop stamps the highest ν of its
  conflict neighbourhood instead (``adaptation.neighbour_prices``): the MAC does not share
  capacity by the prices, and a link jammed by hidden terminals cannot relieve itself by
  its own price alone. Above the price scale ν0 the step grows with ν (relative steps).
- anti-windup: μ_f counts a delay of at most 11·D_f (``MAX_VIOLATION``), and μ_f is
  re-expressed in units of its scale when Table I moves D_f.
- **flow f, at its source**: reads its end-to-end delay d_f (by default the running 95th
  percentile, ``adaptation.delay_statistic``), measured at the destination and echoed
  back in the reverse flow's headers, and sets
  μ_f ← [μ_f + γ_f (d_f − D_f)]⁺; μ_f goes into the header of its packets.

The update rules are :mod:`cosim.double_price`'s, the same functions that iterate on the
model, with the same step-size scaling; only y_l, ĉ_l and d_f are measured here.
- **loop h, at its controller**: κ_h = the path price of its sensor flow (read from the
  last sensor packet) + that of its control flow (echoed by the plant in the sensor
  packets); rate z_h = U_h'^{-1}(κ_h) (eq. 32), sampling time T_h = L / z_h.
- **outer loop (Table I)**: every ``outer_period`` each loop with ``delay_requirement:
  optimal`` compares its sampling time with its delay requirement D_h and takes one step
  of the adjustment, starting from the W^l lower bound D^l_h (computed on the model).

The echo through the reverse flow is modelled by :class:`cosim.network_federate.Flow`
fields (``price_at_dst``, ``price_echoed``, ``delay_echoed``) that the packet federate
fills when packets are delivered, exactly when the headers would carry them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .double_price import flow_price_update, link_price_update, margin_from_prices, rate_from_price
from .rti import Time
from .series import DecimatedSeries

# the measured delay counts at most 11·D_h against its requirement: anti-windup of μ_f (a
# congestion collapse of seconds cannot wind it up for minutes) that still lets the delay
# spikes of a MAC at its knee (DCF: 0.1-0.5 s) count
MAX_VIOLATION = 10.0

TRACE_LINK_SCHEMA = {
    "title": "cosim.LinkPrice",
    "description": "A link's cross-layer state after an update",
    "type": "object",
    "properties": {
        "t": {"type": "number"}, "link": {"type": "string"},
        "nu": {"type": "number", "description": "congestion price ν_l"},
        "sigma": {"type": "number", "description": "virtual link capacity margin σ_l [bit/s]"},
        "y": {"type": "number", "description": "arrival rate [bit/s]"},
        "c_hat": {"type": "number", "description": "service rate while backlogged [bit/s]"},
        "lam": {"type": "number", "description": "λ_l = Σ_{f∈F(l)} μ_f, from the headers"},
    },
    "required": ["t", "link", "nu", "sigma", "y", "c_hat", "lam"],
}
TRACE_LOOP_SCHEMA = {
    "title": "cosim.LoopRate",
    "description": "A loop's cross-layer state after an update",
    "type": "object",
    "properties": {
        "t": {"type": "number"}, "loop": {"type": "string"},
        "kappa": {"type": "number", "description": "κ_h, the sum of prices on its two flows"},
        "rate": {"type": "number", "description": "z_h [bit/s]"},
        "T": {"type": "number", "description": "sampling time T_h [s]"},
        "D": {"type": "number", "description": "delay requirement D_h [s]"},
        "mu_sensor": {"type": "number"}, "mu_control": {"type": "number"},
        "delay_sensor": {"type": "number"}, "delay_control": {"type": "number"},
    },
    "required": ["t", "loop", "kappa", "rate", "T", "D", "mu_sensor", "mu_control", "delay_sensor", "delay_control"],
}
LINK_FORMAT = b'{"t":%r,"link":"%s","nu":%r,"sigma":%r,"y":%r,"c_hat":%r,"lam":%r}'
LOOP_FORMAT = b'{"t":%r,"loop":"%s","kappa":%r,"rate":%r,"T":%r,"D":%r,"mu_sensor":%r,"mu_control":%r,"delay_sensor":%r,"delay_control":%r}'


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
    nu: float = 0.0
    sigma: float = 0.0
    c_hat: float = 0.0
    y: float = 0.0
    lam: float = 0.0
    sent: int = 0
    delivered: int = 0
    backlogged: float = 0.0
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
    mu: dict = field(default_factory=lambda: {"sensor": 0.0, "control": 0.0})
    kappa: float = 0.0
    rate: float = 0.0
    periods: list = field(default_factory=list)  # T_h at each update, for the outer loop
    history: DecimatedSeries = field(default_factory=lambda: DecimatedSeries(("t", "T", "D")))  # at each update


class CrossLayerFederate:
    """The algorithm's clock: one federate whose grants are the update instants."""

    name = "cross_layer"

    def __init__(self, experiment, network_federate, loops: list[LoopState], utilities: list, trace=None) -> None:
        from .double_price import price_scale, step_sizes
        from .optimization import ProfiledDelay, QueueDelay, network_model

        a = experiment.adaptation
        self.params = a
        self.net = network_federate.network
        self.capacity = experiment.network.capacity
        self.bits = 8 * experiment.network.packet_size
        self.loops = loops
        self.flows = network_federate.flows
        # what the destinations echo as the flow's delay d_f: a quantile ("should not exceed
        # one sampling time", per packet) or the mean of eq. 21
        network_federate.delay_quantile = None if a.delay_statistic == "mean" else float(a.delay_statistic)
        # the step sizes, scaled once from the model (double_price.step_sizes): β per link in
        # fractions of c, γ_f per flow in relative delay violation
        model = network_model(experiment)
        D = [lp.sampling.period for lp in experiment.loops]
        for lp in loops:
            D[lp.index] = lp.D
        # ν0 (an LP: W^l) does not depend on D: computed once, not at every step of Table I
        self.nu0 = price_scale(model, utilities)
        self.beta, self.gamma = step_sizes(model, utilities, D, beta=a.beta, gamma=a.gamma, nu0=self.nu0)
        self._model, self._utilities, self._D = model, utilities, D
        used = {link: i for i, link in enumerate(model.links)}
        self.links = [LinkState(l, c_hat=self.capacity, phi=model.phi[used[(l.src, l.dst)]])
                      for l in self.net.link_list if (l.src, l.dst) in used]
        # prices start at the model's price scale ν0 (any ν(0) ≥ 0 converges, Proposition 2;
        # starting at 0 means the largest rates and queues flooded before the prices react)
        nu0 = self.nu0
        for s in self.links:
            if a.delay_model == "profiled":  # φ_l fitted online to this link's (σ, delay) measurements
                s.phi = ProfiledDelay(float(self.bits))
            elif s.phi is None:
                s.phi = QueueDelay(float(self.bits))
            s.nu = s.link.price = nu0
        self._neighbours = None
        if a.neighbour_prices == "on" or (a.neighbour_prices == "auto" and experiment.network.mac == "dcf"):
            from network.conflict import conflict_graph

            keys = [(s.link.src, s.link.dst) for s in self.links]
            g = conflict_graph(keys, self.net.topology.positions, experiment.network.cs_range)
            index = {k: i for i, k in enumerate(keys)}
            self._neighbours = [[index[n] for n in g.neighbors(k)] for k in keys]
        # NOTES: without a floor on σ the iteration diverges (μ = 0 at the start → σ → 0)
        self.sigma_min = self.bits / (10 * max(D))
        self._next: Time = (a.update_period, 0)
        self._next_outer = a.outer_period
        self.trace = trace
        if trace is not None:
            self._link_channel = trace.channel("/adaptation/links", TRACE_LINK_SCHEMA)
            self._loop_channel = trace.channel("/adaptation/loops", TRACE_LOOP_SCHEMA)

    # ---------------------------------------------------------------- federate protocol

    def next_event_time(self) -> Time:
        return self._next

    def receive(self, message, time: Time) -> None:
        raise RuntimeError("the cross-layer federate takes no messages")

    def time_advance_grant(self, time: Time) -> None:
        t = time[0]
        tau = self.params.update_period
        for state in self.links:
            self._update_link(state, t, tau)
        if self._neighbours is not None:
            # a hop stamps the highest price of its conflict neighbourhood: over a contention
            # MAC the flows that jam a congested link (hidden terminals) pay for it too; the
            # max (not the sum) keeps a single collision domain's price at ν
            nu = [s.nu for s in self.links]
            for s, nb in zip(self.links, self._neighbours):
                s.link.price = max([s.nu] + [nu[j] for j in nb])
        for loop in self.loops:
            self._update_loop(loop, t)
        if t + 1e-12 >= self._next_outer:
            self._next_outer += self.params.outer_period
            tuned = [loop for loop in self.loops if loop.tune]
            for loop in tuned:
                self._table_one_step(loop)
            if tuned:
                self._follow_delay_requirements(tuned)
        self._next = (t + tau, 0)

    def _follow_delay_requirements(self, tuned: list[LoopState]) -> None:
        """γ_f, μ_f's scale μ0_f and σ_min all depend on D: follow Table I's new D_h.

        μ_f keeps its value in units of μ0_f(D) (γ_f = γ̂ μ0_f / D_f): the price of a flow
        whose requirement moved is re-expressed, not reset, and its step stays γ̂ relative
        (μ0 ∝ 1/D² for φ = L/σ, so a μ_f set at a 4 ms requirement would otherwise take
        64× as many updates to unwind at 16 ms)."""
        from .double_price import step_sizes

        old = {lp.name: (lp.sensor.index, lp.control.index, self.gamma[lp.sensor.index] * self._D[lp.index],
                         self.gamma[lp.control.index] * self._D[lp.index]) for lp in tuned}
        for lp in tuned:
            self._D[lp.index] = lp.D
        _, self.gamma = step_sizes(self._model, self._utilities, self._D, beta=self.params.beta, gamma=self.params.gamma,
                                   nu0=self.nu0)
        for lp in tuned:
            fs, fc, mu0s, mu0c = old[lp.name]
            lp.mu["sensor"] *= self.gamma[fs] * lp.D / mu0s
            lp.mu["control"] *= self.gamma[fc] * lp.D / mu0c
        self.sigma_min = self.bits / (10 * max(self._D))

    # ---------------------------------------------------------------- the entities

    def _update_link(self, s: LinkState, t: float, tau: float) -> None:
        link, c = s.link, self.capacity
        sent, delivered = link.stats.sent, link.stats.delivered
        backlogged = link.backlogged_until(t)
        busy = backlogged - s.backlogged
        s.y = (sent - s.sent) * self.bits / tau
        if busy > 0.05 * tau:  # enough backlogged time to measure the service rate
            s.c_hat = (delivered - s.delivered) * self.bits / busy
        elif busy == 0 and sent == s.sent:
            s.c_hat = c  # idle: nothing observed, the link could take the channel
        s.sent, s.delivered, s.backlogged = sent, delivered, backlogged
        if hasattr(s.phi, "add"):  # profile φ: the margin the link had, and the delay it gave
            stats = link.stats   # the mean delay since the last update, from running counters
            if stats.delivered > s.delay_samples and s.c_hat > s.y:
                s.phi.add(s.c_hat - s.y, (stats.delay_sum - s.delay_sum) / (stats.delivered - s.delay_samples))
            s.delay_samples, s.delay_sum = stats.delivered, stats.delay_sum
        # λ_l = Σ_{f∈F(l)} μ_f from the delay prices in the headers (eq. 33)
        s.lam = sum(link.mu_seen.values())
        s.sigma = margin_from_prices(s.phi, s.nu, s.lam, self.sigma_min, c)
        # above its scale ν0 the step grows with the price (relative steps): a link whose
        # price must rise several-fold (a DCF link starved by hidden terminals) gets there in
        # proportionally fewer updates; at and below ν0 it is the model's β
        s.nu = float(link_price_update(s.nu, s.y, s.sigma, s.c_hat, self.beta * max(1.0, s.nu / self.nu0)))
        link.price = s.nu
        if self.trace is not None:
            self.trace.write(self._link_channel, t, LINK_FORMAT % (t, link.name.encode(), s.nu, s.sigma, s.y, s.c_hat, s.lam))

    def _update_loop(self, lp: LoopState, t: float) -> None:
        sensor, control = lp.sensor, lp.control
        for name, flow in (("sensor", sensor), ("control", control)):
            d = flow.delay_echoed
            if d is not None:  # the source knows its flow's delay once the destination echoed it
                lp.mu[name] = float(flow_price_update(lp.mu[name], d, lp.D, self.gamma[flow.index], MAX_VIOLATION))
            flow.mu = lp.mu[name]
        # κ_h: the sensor path price read at the controller + the control path price echoed by the plant
        lp.kappa = (sensor.price_at_dst or 0.0) + (control.price_echoed or 0.0)
        u = lp.utility
        lp.rate = rate_from_price(u, lp.kappa, getattr(u, "z_min", 0.0), getattr(u, "z_max", math.inf))
        lp.policy.set_rate(lp.rate, self.bits)
        lp.periods.append(lp.policy.period)
        lp.history.add(t, lp.policy.period, lp.D)
        if self.trace is not None:
            self.trace.write(self._loop_channel, t, LOOP_FORMAT % (
                t, lp.name.encode(), lp.kappa, lp.rate, lp.policy.period, lp.D, lp.mu["sensor"], lp.mu["control"],
                sensor.delay_echoed or 0.0, control.delay_echoed or 0.0))

    def _table_one_step(self, lp: LoopState) -> None:
        """One step of Table I on D_h, from the mean sampling time since the last step."""
        if not lp.periods:
            return
        T = float(np.mean(lp.periods))
        lp.periods.clear()
        eps = self.params.epsilon
        if 0 <= T - lp.D <= eps:
            return  # optimal: 0 ≤ T_h − D_h ≤ ε
        if lp.D < T - eps:
            lp.D += lp.step / lp.m
        elif lp.D > T:
            lp.D -= lp.step / lp.m
            lp.m += 1

    def summary(self) -> dict:
        return {
            "links": [{"name": s.link.name, "nu": s.nu, "sigma": s.sigma, "c_hat": s.c_hat, "y": s.y} for s in self.links if s.link.stats.sent],
            "loops": {lp.name: {"kappa": lp.kappa, "rate": lp.rate, "sampling_time": lp.policy.period,
                                "delay_requirement": lp.D, "settle_time": settle_time(lp.history.column("t"), lp.history.column("T"))} for lp in self.loops},
        }


def settle_time(t, T, band: float = 0.05, tail: float = 0.2) -> float | None:
    """First time after which T_h (sampled at times t) stays within ±band of its final value
    (None: never).

    The final value is the median of T_h over the last ``tail`` of the run, not its last
    sample: a last sample at the edge of the measurement noise would shift the band.
    """
    if not len(t):
        return None
    t, T = np.asarray(t), np.asarray(T)
    final = float(np.median(T[t >= t[0] + (1 - tail) * (t[-1] - t[0])]))
    outside = np.nonzero(np.abs(T - final) > band * final)[0]
    if not len(outside):
        return float(t[0])
    return None if outside[-1] + 1 >= len(t) else float(t[outside[-1] + 1])

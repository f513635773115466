"""The two ends of one NCS loop as federates: the plant's node and the controller's node.

At every sampling instant t_k of the loop (T_k from its :class:`~cosim.federates.sampling.SamplingClock`):

1. ``SENSE``   (t_k, 0) the plant node samples the plant output y(t_k) and sends it;
2. ``CONTROL`` (t_k, 1) the controller node takes the newest sample that has arrived,
   forms e_k = r(t_k) − ỹ_k, steps the controller FMU over [t_k, t_k + T_k] with e_k held
   and sends its step-averaged output — the IPESH-discretized controller's output
   u_k = C_d x_k + D_d e_k, available at t_k because e_k is held over the step;
3. ``ACTUATE`` (t_k, 2) the plant node takes the newest control that has arrived, holds it
   (and the disturbance sample) over [t_k, t_k + T_k] and steps the plant FMU.

"Newest" means the highest sequence number received by the instant: a packet is used at the
first sampling instant at or after its arrival; a late packet older than one already used
is ignored; with nothing new the last value is held (zero before the first packet).

With wave variables (the default, paper Fig. 3) the packets carry waves and each end runs
a "b" block (:mod:`cosim.control.wave`) around its FMU; a wave is used once, and a step with no new
wave uses the configured passive fill (energy hold by default). The plant node then acts once per
instant, at ``ACTUATE``: it solves its b block with the plant's IPESH response, steps, and
sends the backward wave, which the controller uses at its next instant — in discrete time
the wave loop is algebraic, and this one-sample delay is what breaks it (the plant's
averaged output over [t_k, t_k+T_k] is not physically known before t_{k+1} anyway).

Why the b blocks live here, in the endpoint federates, and not inside the FMUs: they are
the loop's network interface, not part of the plant or the controller. Kept out of the
FMUs, the same plant FMU runs with or without them, the fill rule for lost packets sits
next to the receive logic it depends on, and the controller-side algebraic loop through
the controller's feedthrough D_d(T_k) is solved in closed form from the IPESH response
(:class:`_Port`), which changes with every new sampling time.
"""

from __future__ import annotations

from bisect import bisect_right

from typing import Callable

from cosim.fmu.endpoint import Endpoint
from cosim.federates.network_federate import Flow, Packet
from cosim.federates.rti import RTI, Time
from cosim.federates.sampling import SamplingClock
from cosim.federates.series import DecimatedSeries
from cosim.federates.signals import ReferenceSignal, WhiteNoise

SENSE, CONTROL, ACTUATE = 0, 1, 2


class LoopRecord:
    """What the report needs of a loop, accumulated as the run goes, in bounded memory: the
    tracking error exactly, the samples (t, r, y, T) as a :class:`~cosim.federates.series.DecimatedSeries`
    (all of them up to 16,384, then every stride-th) for the plots and the median sampling time."""

    def __init__(self, name: str, metrics_from: float, breaks: list[float] = ()) -> None:
        self.name = name
        self.metrics_from = metrics_from
        self.series = DecimatedSeries(("t", "r", "y", "T"))
        self.t, self.r, self.y, self.T = self.series.columns
        self.abs_error_time = 0.0  # ∫|r − y| dt after metrics_from, e held over each step
        self.time = 0.0
        # the network's event instants (network.events): the worst |r − y| from each to the next
        self.breaks = list(breaks)
        self.worst = [0.0] * len(self.breaks)
        self.error_time = [[0.0, 0.0] for _ in self.breaks]  # ∫|r − y| dt and its time, from each to the next

    def add(self, t: float, r: float, y: float, T: float) -> None:
        self.series.add(t, r, y, T)
        if self.breaks:
            k = bisect_right(self.breaks, t) - 1
            if k >= 0:
                e = abs(r - y)
                if e > self.worst[k]:
                    self.worst[k] = e
                acc = self.error_time[k]
                acc[0] += e * T
                acc[1] += T
        if t >= self.metrics_from:
            self.abs_error_time += abs(r - y) * T
            self.time += T

    @property
    def samples(self) -> int:
        """Instants recorded (kept in the series or not)."""
        return self.series.offered

    @property
    def tracking_error(self) -> float:
        return self.abs_error_time / self.time if self.time > 0 else float("nan")


class PlantNode:
    """The plant FMU with its sampler and actuator; node ``flow_out.src``."""

    def __init__(
        self,
        name: str,
        rti: RTI,
        network: int,
        model: Endpoint,
        clock: SamplingClock,
        reference: ReferenceSignal,
        noise: WhiteNoise | None,
        sensor_flow: Flow,
        record: LoopRecord,
        trace: Callable[[float, bytes], None] | None,
        trace_format: bytes,
    ) -> None:
        self.name = name
        self.rti, self.network, self.model, self.clock = rti, network, model, clock
        self.reference, self.noise, self.flow = reference, noise, sensor_flow
        self.record, self.trace, self.trace_format = record, trace, trace_format
        self.has_disturbance = noise is not None
        self._next: Time = (0, SENSE)
        self._seq = 0
        self._control = 0.0  # newest control received
        self._control_seq = -1
        self._control_sent = -1.0

    def next_event_time(self) -> Time:
        return self._next

    def receive(self, packet: Packet, time: Time) -> None:
        if packet.seq > self._control_seq:
            self._control_seq = packet.seq
            self._control = packet.value
            self._control_sent = packet.sent

    def time_advance_grant(self, time: Time) -> None:
        t, phase = time[0] / 1e9, time[1]
        T = self.clock.instant(t)
        if phase == SENSE:
            self._y = y = self.model.y[0]
            self.rti.send(self.network, Packet(self.flow, self._seq, t, y), time)
            self._seq += 1
            self._next = (time[0], ACTUATE)
            return
        model = self.model
        u = self._control
        model.u[0] = u
        w = 0.0
        if self.has_disturbance:
            w = model.u[1] = self.noise.held_value(t, T)
        y = self._y
        r = self.reference(t, self.clock.k)
        self.record.add(t, r, y, T)
        if self.trace is not None:
            age = t - self._control_sent if self._control_seq >= 0 else -1.0
            self.trace(t, self.trace_format % (t, self.clock.k, r, y, r - y, u, w, T, age))
        model.step(t, T)
        self._next = (self.clock.next_ns, SENSE)


class ControllerNode:
    """The controller FMU; node ``flow_out.src``.

    What it sends at t_k is a function of what it received up to t_k: with
    ``step_average`` the output after stepping over [t_k, t_k + T_k] with e_k held — the
    step average of an FMU that reports it (the built-in's ``y_avg``: the IPESH output
    u_k = C_d x_k + D_d e_k); otherwise the output read after setting e_k and before the
    step, u_k = y(t_k) = C x_k + D e_k (the zero-order-hold controller). Reading any other
    FMU's output after its step would use x_{k+1}: one step ahead of time.
    """

    def __init__(
        self,
        name: str,
        rti: RTI,
        network: int,
        model: Endpoint,
        clock: SamplingClock,
        reference: ReferenceSignal,
        control_flow: Flow,
        step_average: bool = True,
    ) -> None:
        self.name = name
        self.rti, self.network, self.model, self.clock = rti, network, model, clock
        self.reference, self.flow = reference, control_flow
        self.step_average = step_average
        self._next: Time = (0, CONTROL)
        self._seq = 0
        self._sample = 0.0
        self._sample_seq = -1

    def next_event_time(self) -> Time:
        return self._next

    def receive(self, packet: Packet, time: Time) -> None:
        if packet.seq > self._sample_seq:
            self._sample_seq = packet.seq
            self._sample = packet.value

    def time_advance_grant(self, time: Time) -> None:
        t = time[0] / 1e9
        T = self.clock.instant(t)
        model = self.model
        model.u[0] = self.reference(t, self.clock.k) - self._sample
        if self.step_average:
            model.step(t, T)
            u = model.y[0]
        else:
            model.set_inputs(t)
            u = model.y[0]
            model.step(t, T)
        self.rti.send(self.network, Packet(self.flow, self._seq, t, u), time)
        self._seq += 1
        self._next = (self.clock.next_ns, CONTROL)


class _Port:
    """The IPESH affine response of an endpoint whose linear model and state are known, as
    plain floats per T (the plant's :meth:`response` is what :class:`_ProbePort` measures).

    Over the step starting at t_k with input u and disturbance w held, the step-averaged
    output is ȳ = C_d x(k) + D_d u + D_dw w (SISO); this gives (C_d row, D_d, D_dw).
    """

    def __init__(self, lti) -> None:
        from cosim.control.ipesh import integrals

        self._integrals = integrals
        self.lti = lti
        self._cache: dict[float, tuple[list[float], float, float]] = {}

    def at(self, T: float) -> tuple[list[float], float, float, float]:
        """(C_d row, D_d, D_dw, c): ȳ = C_d x(k) + D_d u + D_dw w + c, where c carries the
        operating point of a linearized FMU — ȳ = y_op + C_d (x − x_op) + D_d (u − u_op)
        + D_dw (w − w_op) + C F2 f_op / T — and is 0 for a model about the origin."""
        hit = self._cache.get(T)
        if hit is None:
            lti = self.lti
            A, B, C, D, Bw = lti.A, lti.B, lti.C, lti.D, lti.Bw
            _, F1, F2 = self._integrals(A, T)
            cd = (C[:1] @ F1 / T).ravel()
            dd = float(D[0, 0] + (C[:1] @ F2 @ B[:, :1] / T)[0, 0])
            ddw = float((C[:1] @ F2 @ Bw[:, :1] / T)[0, 0]) if Bw.shape[1] else 0.0
            c = 0.0
            if lti.x_op is not None:
                c = float(lti.y_op - cd @ lti.x_op - dd * lti.u_op - ddw * lti.w_op + (C[:1] @ F2 @ lti.f_op / T)[0])
            if len(self._cache) > 256:
                self._cache.clear()
            hit = self._cache[T] = (cd.tolist(), dd, ddw, c)
        return hit

    def response(self, model, t: float, T: float, w: float | None) -> tuple[float, float]:
        """(a, d) of ȳ = a + d·u over the coming step, from the state the model outputs
        after its first output (y, x[1..n]) and the held disturbance ``w``."""
        cd, d, ddw, a = self.at(T)
        if w is not None:
            a += ddw * w
        y = model.y
        for i in range(len(cd)):
            a += cd[i] * y[1 + i]
        return a, d


class _ProbePort:
    """The IPESH response of a plant whose state is unknown (a co-simulation FMU identified
    as a black box), measured on the FMU itself by
    :meth:`cosim.fmu.instance.FMUModel.probe_response` from a saved state."""

    def __init__(self, substeps: int = 8) -> None:
        self.substeps = substeps

    def response(self, model, t: float, T: float, w: float | None) -> tuple[float, float]:
        return model.probe_response(t, T, w, self.substeps)


class _ObserverPort:
    """The IPESH response of a plant whose state is unknown and cannot be saved (a
    co-simulation FMU identified as a black box): ȳ = C_d x̂(k) + D_d u + D_dw w + c, with
    x̂(k) from a steady-state Kalman filter on the identified model
    (:class:`cosim.control.observer.Observer`).

    What the filter needs it reads from the model the node passes: y(k) in ``y[0]`` (the
    output at the end of the last step) and the input and disturbance held over that step,
    still in ``u`` — what the FMU was actually driven with. So :meth:`response` must be
    called once per instant, before the new input is set; the node needs no other call.
    """

    def __init__(self, lti) -> None:
        from cosim.control.observer import Observer

        self.ipesh = _Port(lti)
        self.observer = Observer(lti)
        self._T: float | None = None  # the step just taken; None before the first

    def response(self, model, t: float, T: float, w: float | None) -> tuple[float, float]:
        y, u = model.y[0], model.u
        if self._T is None:
            x = self.observer.first(y, u[0], T)
        else:
            x = self.observer.update(y, u[0], u[1] if w is not None else 0.0, self._T)
        self._T = T
        cd, d, ddw, a = self.ipesh.at(T)
        if w is not None:
            a += ddw * w
        for i in range(len(cd)):
            a += cd[i] * x[i]
        return a, d


class WavePlantNode(PlantNode):
    """Plant end with the wave-variable ("b") block of paper Fig. 3.

    Once per instant, at ``ACTUATE``: take the newest forward wave u_p, solve the b block
    with the plant's IPESH response ȳ = a_p + d_p τ (a_p = C_d x(k) + D_dw w, d_p = D_d),
    hold τ and w over the step, and send the backward wave v_p. The model's outputs are
    (y, x[1..n]).
    """

    def __init__(self, *args, side, port: _Port, n_states: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.side, self.port, self.n = side, port, n_states
        self._next = (0, ACTUATE)

    def receive(self, packet: Packet, time: Time) -> None:
        if self.side.rx.push(packet.value, packet.seq, packet.period):
            self._control_seq = packet.seq
            self._control_sent = packet.sent

    def time_advance_grant(self, time: Time) -> None:
        t = time[0] / 1e9
        T = self.clock.instant(t)
        model = self.model
        y = model.y
        w = self.noise.held_value(t, T) if self.has_disturbance else 0.0
        a_p, dp = self.port.response(model, t, T, w if self.has_disturbance else None)
        tau, _, v_p = self.side.step(a_p, dp, None, T)
        model.u[0] = tau
        if self.has_disturbance:
            model.u[1] = w
        y_now = y[0]
        k = self.clock.k
        r = self.reference(t, k)
        self.record.add(t, r, y_now, T)
        if self.trace is not None:
            age = t - self._control_sent if self._control_seq >= 0 else -1.0
            self.trace(t, self.trace_format % (t, k, r, y_now, r - y_now, tau, w, T, age))
        model.step(t, T)
        self.rti.send(self.network, Packet(self.flow, k, t, v_p, T), time)
        self._next = (self.clock.next_ns, ACTUATE)


class WaveControllerNode(ControllerNode):
    """Controller end with the wave-variable block: the algebraic loop through D_d is
    solved in closed form (:func:`cosim.control.wave.controller_solve`); the model's outputs are
    (y_avg, x[1..n])."""

    def __init__(self, *args, side, port: _Port, n_states: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.side, self.port, self.n = side, port, n_states

    def receive(self, packet: Packet, time: Time) -> None:
        self.side.rx.push(packet.value, packet.seq, packet.period)

    def time_advance_grant(self, time: Time) -> None:
        t = time[0] / 1e9
        T = self.clock.instant(t)
        model = self.model
        y = model.y
        cd, d, _, a = self.port.at(T)
        for i in range(self.n):
            a += cd[i] * y[1 + i]
        e, _, u_c = self.side.step(self.reference(t, self.clock.k), a, d, None, T)
        model.u[0] = e
        model.step(t, T)
        self.rti.send(self.network, Packet(self.flow, self.clock.k, t, u_c, T), time)
        self._next = (self.clock.next_ns, CONTROL)

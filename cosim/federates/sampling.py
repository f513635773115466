"""Sampling policies: how each loop chooses its sampling time T_k at every instant t_k.

Both ends of a loop sample at the same instants t_{k+1} = t_k + T_k. A loop's
:class:`SamplingClock` fixes T_k once per instant from the loop's policy and both the plant
and the controller federates read it (in a deployed system T_k would travel in the packet
header; inside one co-simulation sharing the clock is the same thing without the bytes).

A policy is anything with ``next_period(t, k) -> float``; ``fixed`` is the constant one. The
``adaptive`` policy of the cross-layer algorithm implements the same method, fed by the
prices the network carries.
"""

from __future__ import annotations

from typing import Protocol, Union

from cosim.federates.streams import STREAM_PHASE, rng


def loop_phase(phase: Union[str, float], period: float, seed: int, index: int) -> float:
    """Loop ``index``'s phase φ in seconds: its instants are t_0 = 0, then φ + k·T.

    ``aligned``: φ = 0, every loop samples at the same instants (the paper's ns-2 runs do).
    ``random``: φ uniform in [0, T_0) from the experiment's seed, one draw per loop, as
    independent clocks would be. A number is φ itself.
    """
    if phase == "aligned":
        return 0.0
    if phase == "random":
        return float(rng(seed, STREAM_PHASE, index).uniform(0.0, period))
    return float(phase)


class SamplingPolicy(Protocol):
    def next_period(self, t: float, k: int) -> float:
        """The sampling time T_k to use from instant t_k (the k-th instant) on."""


class FixedSampling:
    """T_k = T for every k."""

    def __init__(self, period: float) -> None:
        self.period = period

    def next_period(self, t: float, k: int) -> float:
        return self.period


class SamplingClock:
    """The sampling instants of one loop, shared by its plant and its controller.

    The first instant is t = 0; with a phase φ the next is T_0 + φ, so the loop samples at
    φ + k·T from then on (independent clocks). Instants are kept in integer nanoseconds, so they do not drift: 160 steps of 12.5 ms
    end at exactly 2 s, not at 1.9999999999999782 s. T_k is therefore a multiple of 1 ns,
    and the same T_k is always the same float (the FMUs cache their exponentials by it).
    ``next_ns`` is the next instant as the RTI's logical time; ``next_t`` and ``period`` are
    it and T_k in seconds, for what the federates compute.
    """

    def __init__(self, policy: SamplingPolicy, phase: float = 0.0) -> None:
        self.policy = policy
        self._phase_ns = int(round(phase * 1e9))
        self.k = -1
        self.t = -1.0
        self.period = 0.0
        self.next_t = 0.0
        self.next_ns = 0
        self._ns = 0

    def instant(self, t: float) -> float:
        """Enter instant ``t`` (idempotent within the instant); return its T_k."""
        if t != self.t:
            self.k += 1
            self.t = t
            if self.k:
                self._ns = self.next_ns
            step = max(1, int(round(self.policy.next_period(t, self.k) * 1e9)))
            if not self.k:
                step += self._phase_ns  # the first interval is T_0 + φ: the loop's phase
            self.next_ns = self._ns + step
            self.period = step / 1e9
            self.next_t = self.next_ns / 1e9
        return self.period

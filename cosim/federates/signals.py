"""Exogenous signals of a loop: the reference r(t) and the white-noise disturbance w.

The disturbance is continuous white noise of power spectral density Q
(E[w(t) w(t+τ)] = Q δ(τ), paper eq. 8) applied through a zero-order hold. Held over a step
of length h while the noise is on for τ ≤ h seconds of it, the held value that carries the
same integrated noise ∫w dt ~ N(0, Q τ) is w_k = sqrt(Q τ) / h · n_k with n_k ~ N(0, 1);
for τ = h that is the familiar variance Q / h. For an integrator plant (the robot joint)
this is exact in distribution at every sampling instant whatever the step sequence; for
a plant with dynamics it is exact to first order in h.
"""

from __future__ import annotations

import math

import numpy as np

from cosim.scenario.experiment import Bursts, Reference


class ReferenceSignal:
    """r(t) = offset + amplitude·sin(2π t / period) (or per sample: sin(2π k / samples));
    ``offset`` includes ``y_op``, the loop's plant output at its operating point, when
    ``spec.about`` is ``operating_point``."""

    def __init__(self, spec: Reference, y_op: float = 0.0) -> None:
        self.amplitude = spec.amplitude
        self.offset = spec.offset + (y_op if spec.about == "operating_point" else 0.0)
        self.per_sample = spec.form == "per_sample"
        self.omega = 2 * math.pi / (spec.samples if self.per_sample else spec.period)
        self.period = spec.period

    def __call__(self, t: float, k: int = 0) -> float:
        return self.offset + self.amplitude * math.sin(self.omega * (k if self.per_sample else t))


def loop_reference(experiment, plant_ep, plant_model=None) -> ReferenceSignal:
    """The reference of the loop whose plant is ``plant_ep`` (a resolved endpoint): the
    experiment's, around that plant's operating-point output unless ``about: zero``.
    ``plant_model``, loaded and not yet stepped: a third-party plant that the run needs no
    linear model of, linearized about its start, gives that output itself."""
    spec = experiment.reference
    if spec.about == "zero":
        return ReferenceSignal(spec)
    from cosim.fmu.models import operating_output

    if (plant_model is not None and plant_ep.third_party and plant_ep.lti is None
            and plant_ep.spec.linearization.about == "start"):
        return ReferenceSignal(spec, float(plant_model.y[0]))  # y at the start: y_op of a linearization about it
    return ReferenceSignal(spec, operating_output(plant_ep))


class WhiteNoise:
    """Zero-order-held white noise of PSD ``psd``, on during ``bursts`` (always if None)."""

    BLOCK = 4096  # normal draws are made in blocks: one numpy call per 4096 steps

    def __init__(self, psd: float, bursts: Bursts | None, rng: np.random.Generator) -> None:
        self.psd = psd
        self.bursts = bursts
        self._rng = rng
        self._draws = rng.standard_normal(self.BLOCK)
        self._i = 0

    def on_time(self, t: float, h: float) -> float:
        """Seconds of [t, t + h) during which the noise is on."""
        b = self.bursts
        if b is None:
            return h
        if t + h <= b.start:
            return 0.0
        total, end = 0.0, t + h
        k = max(0, math.floor((t - b.start) / b.every))
        while True:
            on0 = b.start + k * b.every
            if on0 >= end:
                return total
            total += max(0.0, min(end, on0 + b.duration) - max(t, on0))
            k += 1

    def held_value(self, t: float, h: float) -> float:
        """The value to hold on the disturbance input over [t, t + h)."""
        if self.psd == 0.0:
            return 0.0
        tau = self.on_time(t, h)
        if tau <= 0.0:
            return 0.0
        if self._i == self.BLOCK:
            self._draws = self._rng.standard_normal(self.BLOCK)
            self._i = 0
        n = self._draws[self._i]
        self._i += 1
        return math.sqrt(self.psd * tau) / h * float(n)

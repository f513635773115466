"""The step rule of the online prices.

:class:`RelativeStep` moves one price (a link's ν_l, a flow's μ_f) by a measured demand /
supply ratio, multiplicatively and with an Rprop-adapted gain.
"""

from __future__ import annotations

import math


class RelativeStep:
    """One price's update for a demand/supply ``ratio`` (its constraint holds at ratio ≤ 1).

    p ← p·ratio^g with the ratio clipped to [1/e, e]: a projected gradient step in log p on
    the log of the ratio, so any start is reached in a number of updates that grows with the
    log of its distance, and no single measurement moves a price by more than e^±g. A price
    near 0 steps as if it were unit/100, so that it can reach 0 and rise again.

    The gain g adapts as in Rprop (Riedmiller & Braun 1993): ×``grow`` while the gradient
    keeps its sign (far from the answer: up to ``high``·step), ×``shrink`` when it flips
    (at the answer, measurement noise, a MAC's knee: down to ``low``·step), so the price
    travels fast from any start and sits still once there. Within ``near`` of the answer
    (|log ratio| ≤ near) the gain does not grow but decays ×``decay``: a noisy measurement
    about the answer keeps one sign for long stretches (a delay quantile that barely depends
    on the rate, interrupted by spikes) and would otherwise read as travel; a ratio of exactly
    1 counts as e^−near (met).
    """

    __slots__ = ("step", "gain", "sign", "high", "up", "near")
    grow, shrink, low, decay = 1.2, 0.5, 0.25, 0.9  # the gain stays within [low, high] × step

    def __init__(self, step: float, high: float = 1.0, up: float = 1.0, near: float = 0.0) -> None:
        self.step = self.gain = step
        self.high, self.up = high, up  # up: the largest log-ratio counted upwards
        self.near = near
        self.sign = 0.0

    def __call__(self, price: float, ratio: float, unit: float) -> float:
        g = min(math.log(min(max(ratio, 1.0 / math.e), math.e)) if ratio > 0 else -1.0, self.up)
        if abs(g) < 1e-9:
            # at the answer up to rounding (max-weight's slots: a delay of exactly D_h): a
            # constraint met with equality holds, and a price with a near band relaxes at its
            # edge — held there, it would stay wherever it was, with nothing to restore it
            g = -self.near
        sign = (g > 0) - (g < 0)
        if sign * self.sign < 0:
            self.gain = max(self.low * self.step, self.gain * self.shrink)
        elif sign and abs(g) <= self.near:
            self.gain = max(self.low * self.step, self.gain * self.decay)
        elif sign:
            self.gain = min(self.high * self.step, self.gain * self.grow)
        self.sign = sign
        return max(0.0, price + max(price, 0.01 * unit) * (math.exp(self.gain * g) - 1.0))

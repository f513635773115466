"""Wave-variable ("b"-block / scattering) interface for the passive NCS loop.

Loop (Wang et al. Fig. 3; Kottenstette et al. architecture)::

    r --> [controller side b] --u_c--> network --u_p--> [plant side b] --tau--> plant
                 ^    |        <--v_c-- network <--v_p--      ^                   |
                 e   y_c                                      +------- y_p -------+

Sources. Kottenstette, Hall, Koutsoukos, Sztipanovits, Antsaklis, "Design of NCS
using passivity", IEEE TCST 21(3) 2013 (tech. report ISIS-08-904); Kottenstette et
al., "Digital control of multiple discrete passive plants over networks", IJSCC 3(2)
2011 (ISIS-09-102); Kottenstette & Antsaklis, ISIS-2007-002 (abstract: Theorem 3 =
sample-and-hold that keeps a passive plant passive, i.e. IPESH; Lemma 2 = discrete
wave variables stay passive under fixed delay and dropouts; Lemma 3 = how to handle
time-varying-delay wave data). Only the first pages of these were readable in the
stored copies, so the equations below are *derived here* (standard Niemeyer-Slotine
scattering in discrete time, IPESH port pairing). They are not copied from a
numbered equation. See tests/cosim/test_wave.py for the checks.

Transform (impedance b > 0, flow f = velocity-like, effort = torque-like)::

    u = (b f + effort)/sqrt(2b),  v = (b f - effort)/sqrt(2b),  u^2 - v^2 = 2 f effort

Plant side (receives u_p, sends v_p; port pair (y_p, tau) with the IPESH pairing,
i.e. y_p is the average of the output over the interval in which tau is held)::

    y_p = a_p + d_p tau                  (plant's affine response, d_p = Dd_p >= 0)
    tau = (sqrt(2b) u_p - b a_p) / (1 + b d_p)
    v_p = sqrt(2b) y_p - u_p

Controller side (sends u_c, receives v_c; r enters at the controller input)::

    y_hat = (sqrt(2b) v_c + y_c)/b,   e = r - y_hat,   y_c = a + d e   (d = Dd(T_k))
    => y_c = (a + d (r - sqrt(2/b) v_c)) / (1 + d/b)       (algebraic loop, closed form)
       u_c = v_c + sqrt(2/b) y_c

Both closed forms are always well posed for d, d_p >= 0 (passive feedthrough).
Reflection coefficients: du_c/dv_c = (b-d)/(b+d) and dv_p/du_p = (b d_p-1)/(b d_p+1).

Zero delay and no loss give u_p = u_c and v_c = v_p. The transform is a bijection,
so y_hat = y_p and tau = y_c: the direct loop e = r - y_p, tau = y_c is recovered
exactly. Steady state (constant r, constant delays, no loss): the waves are
constant, so again y_hat = y_p, and the PI integrator forces e = 0, which gives
y_p = r exactly for any b. No reference scaling is needed. With loss and
zero-fill, a small bias remains (about -1 % at 10 % loss in the tests).

Channel rule (`WaveReceiver`). A packet is used at most once, and late/duplicate
packets (seq <= newest seen) are dropped. With nothing new at a step, the
output is 0 ("zero": what I take Lemma 2/3 to need, but their text was not
readable, so this is unverified), or the
held value capped by the energy actually received and not yet delivered
("energy_hold", an addition of this module). Both guarantee for every N::

    sum_{k<=N} T_k w_out(k)^2 <= sum_{j received by N} T_j w_in(j)^2 <= sum_{j<=N} T_j w_in(j)^2

"hold" (plain zero-order hold of the last wave) breaks this. It is kept for
comparison only. Tracking cost: a passive fill turns each gap into a wave of 0
(a lost forward wave gives tau = -b*y_p, a torque kick). With 10 % loss and a 2-sample delay, the
sine-tracking RMS error is 0.06 for both zero and energy_hold (hold: 0.02).
Adding uniform jitter of 0-2 to 0-4 samples gives 0.15-0.21 for zero and
0.08-0.13 for energy_hold. A packet sent with T_s and used at a step of length
T is rescaled by sqrt(T_s/T), so its energy T*w^2 is preserved when the
sampling time changes.

Choosing b: b = Dd(T) = D + C B T/2 (about 8.5 for the PI at T = 20 ms) makes the
controller side reflectionless ((b-d)/(b+d) = 0). The plant (an integrator, so a
pure mass) always reflects. In simulation (exact plant pairing), tracking is
best for b of about 7-10, and the loop stays bounded for b from 0.5 to 50.
Both sides must use the same b.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["scatter", "unscatter", "controller_solve", "plant_solve", "WaveReceiver",
           "ControllerSide", "PlantSide", "direction_energy", "channel_energy"]


def scatter(flow, effort, b):
    """(flow, effort) -> (u, v) with u**2 - v**2 == 2*flow*effort (lossless); elementwise."""
    k = 1.0 / math.sqrt(2.0 * b)
    return (b * flow + effort) * k, (b * flow - effort) * k


def unscatter(u, v, b):
    """Inverse of `scatter`: (u, v) -> (flow, effort)."""
    k = math.sqrt(2.0 * b) / 2.0
    return (u + v) * k / b, (u - v) * k


def controller_solve(v_c, r, a, d, b):
    """Controller-side b block with the algebraic loop solved: -> (e, y_c, u_c).

    v_c: backward wave used this step; r: reference; the controller output is
    y_c = a + d*e (IPESH: a = Cd x_c(k), d = Dd(T_k) >= 0). Elementwise on arrays
    if d is scalar or diagonal (a vector).
    """
    s = math.sqrt(2.0 / b)
    y_c = (a + d * (r - s * v_c)) / (1.0 + d / b)
    e = r - (s * b * v_c + y_c) / b          # sqrt(2b) = s*b
    return e, y_c, v_c + s * y_c


def plant_solve(u_p, a_p, d_p, b):
    """Plant-side b block: -> (tau, y_p, v_p) with port output y_p = a_p + d_p*tau.

    Exact IPESH pairing: a_p = Cd_p x_p(k) (free-response average over the coming
    interval; for the joint a_p = y(t_k) = 0.3413 x(t_k)), d_p = Dd_p(T_k) = C B T_k/2.
    d_p = 0, a_p = y_avg(k-1) is the no-loop shortcut. It is NOT passivity-preserving
    (the port sees z^-1 H_p(z)): it diverges for b = 50 with a 5-sample delay, T = 20 ms.
    """
    g = math.sqrt(2.0 * b)
    tau = (g * u_p - b * a_p) / (1.0 + b * d_p)
    y_p = a_p + d_p * tau
    return tau, y_p, g * y_p - u_p


class WaveReceiver:
    """Receiving end of one wave direction (scalar): push packets, pop one value per step."""

    __slots__ = ("mode", "last_seq", "_new", "_w", "_dt", "_held", "reservoir", "e_in", "e_out")
    MODES = ("zero", "energy_hold", "hold")

    def __init__(self, mode: str = "zero"):
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {self.MODES}")
        self.mode = mode
        self.last_seq = -1          # newest sequence number accepted
        self._new = False
        self._w = self._held = 0.0
        self._dt = 1.0
        self.reservoir = 0.0        # received energy not yet delivered (>= 0 unless mode="hold")
        self.e_in = self.e_out = 0.0

    def push(self, w: float, seq: int | None = None, dt: float = 1.0) -> bool:
        """Packet arrival (any order); seq=None means 'next'. False if discarded (late/dup)."""
        if seq is None:
            seq = self.last_seq + 1
        elif seq <= self.last_seq:
            return False
        self.last_seq = seq
        self._w, self._dt, self._new = w, dt, True
        en = dt * w * w
        self.e_in += en
        self.reservoir += en
        return True

    def pop(self, dt: float = 1.0) -> float:
        """Wave value to use for a step of length dt (newest unused packet, else the fill rule)."""
        if self._new:
            self._new = False
            w = self._w if dt == self._dt else self._w * math.sqrt(self._dt / dt)
            self._held = w
        elif self.mode == "zero":
            return 0.0
        else:
            w = self._held
            if self.mode == "energy_hold" and dt * w * w > self.reservoir:
                w = math.copysign(math.sqrt(max(self.reservoir, 0.0) / dt), w)
        en = dt * w * w
        self.reservoir -= en
        self.e_out += en
        return w


class ControllerSide:
    """Controller federate's b block. step(...) -> (e, y_c, u_c); send (seq=k, u_c, T_k)."""

    __slots__ = ("b", "rx")

    def __init__(self, b: float, fill: str = "zero"):
        if not b > 0:
            raise ValueError("b must be > 0")
        self.b, self.rx = float(b), WaveReceiver(fill)

    def step(self, r, a, d, v=None, dt: float = 1.0):
        """v: newly received backward wave or None (out-of-order packets: use rx.push first)."""
        if v is not None:
            self.rx.push(v, dt=dt)
        return controller_solve(self.rx.pop(dt), r, a, d, self.b)


class PlantSide:
    """Plant federate's b block. step(...) -> (tau, y_p, v_p); apply tau over [t_k, t_k+1)."""

    __slots__ = ("b", "rx")

    def __init__(self, b: float, fill: str = "zero"):
        if not b > 0:
            raise ValueError("b must be > 0")
        self.b, self.rx = float(b), WaveReceiver(fill)

    def step(self, a_p, d_p=0.0, u=None, dt: float = 1.0):
        if u is not None:
            self.rx.push(u, dt=dt)
        return plant_solve(self.rx.pop(dt), a_p, d_p, self.b)


def direction_energy(sent, received, dt=1.0):
    """Cumulative sum_k dt_k (sent_k^2 - received_k^2); passivity of one direction <=> all >= 0.

    Index k is the sampling step at which a value was sent resp. used (zeros allowed).
    """
    s, q, t = np.asarray(sent, float), np.asarray(received, float), np.asarray(dt, float)
    return np.cumsum(t * (s * s - q * q))


def channel_energy(u_sent, u_recv, v_sent, v_recv, dt=1.0):
    """Energy stored/dissipated in the channel up to each step:

    E(N) = 1/2 sum_{k<=N} T_k [u_c^2 - u_p^2 + v_p^2 - v_c^2]  (u_sent=u_c, u_recv=u_p,
    v_sent=v_p, v_recv=v_c). The channel is passive iff E(N) >= 0 for all N.
    """
    return 0.5 * (direction_energy(u_sent, u_recv, dt) + direction_energy(v_sent, v_recv, dt))

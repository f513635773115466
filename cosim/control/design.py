"""Designing the loop's passive PI controller from the plant's linear model (``gains: auto``).

The controller is the paper's, C(s) = K_p + K_i/s with K_p, K_i ≥ 0 — passive, so the wave
variables keep the loop stable under any delay — and the plant P(s) = C_p (sI − A)⁻¹ B + D
enters with its gain's sign σ taken into the input's scale (the plant sees σ·u): the loop
σ·C·P is a negative-feedback loop with positive gains.

The network enters the design as what it does to the loop at the starting period T₀: the
hold (T₀/2) and one period of delay, e^{−sτ} with τ = ``delay_factor``·T₀ (1.5). The gains
are those of the most integral gain K_i — the loop's gain at the reference's low frequencies,
what tracking needs — at which

    L(s) = σ C(s) P(s) e^{−sτ}

keeps a phase margin ≥ ``phase_margin`` (60°) and a gain margin ≥ ``gain_margin_db``
(6 dB), and whose closed loop (the delay as a Padé approximant, python-control's ``pade``)
is stable. The search runs over ω_c and the PI corner ω_i = ω_c / r: K_p = 1 / |P(jω_c)
(1 + ω_i / jω_c)|, K_i = K_p ω_i, over 160 crossovers and 11 corners. For most plants the
largest K_i is also the widest crossover; where the plant has a zero at the origin (a speed
out of a spring-mass) it is not, and K_i is what tracks. The margins are read from the
frequency response on a grid (:func:`grid_margins`; python-control's ``stability_margins``
of the same response agrees, tests/cosim/test_design.py).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# ω_c / ω_i tried at every crossover: below 1 the integral dominates there (low-gain loops:
# a resonance or a feedthrough above the crossover), above 1 the proportional part
RATIOS = (0.03, 0.1, 0.3, 0.6, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 13.0)


class DesignError(ValueError):
    """No passive PI meets the margins (the message gives the best reached)."""


@dataclass(frozen=True)
class PIDesign:
    kp: float  # K_p = D of the built-in PI
    ki: float  # K_i = C of the built-in PI (A = 0, B = 1)
    sign: float  # σ: the plant's input is multiplied by it
    crossover: float  # ω_c [rad/s]
    phase_margin_deg: float
    gain_margin_db: float
    delay: float  # τ designed for [s]
    period: float  # T₀ [s]
    holds_up_to: float | None = None  # the longest T whose delay the margins still hold at (checked without waves)

    def as_dict(self) -> dict:
        return asdict(self)


def plant_sign(A, B, C, D) -> float:
    """σ = the sign of the plant's gain at low frequency: of lim_{s→0} s^(m−z) P(s), m and z
    its poles and zeros at the origin (an integrator's gain for A = 0; a velocity's zero,
    s/(s² + k), by its slope) — the ratio of the lowest nonzero coefficients of P's
    numerator and denominator."""
    import control as ct

    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    if not A.shape[0]:
        if D[0, 0]:
            return math.copysign(1.0, D[0, 0])
        raise DesignError("the plant's output does not respond to its input")
    num, den = (np.ravel(c[0][0]) for c in ct.tfdata(ct.ss2tf(A, B[:, :1], C[:1], D[:1, :1])))

    def lowest(c):
        c = np.where(np.abs(c) > 1e-10 * np.max(np.abs(c), initial=0.0), c, 0.0)
        nz = np.nonzero(c)[0]
        return c[nz[-1]] if len(nz) else 0.0

    value = lowest(num) / lowest(den) if lowest(den) else 0.0
    if value == 0.0:
        raise DesignError("the plant's output does not respond to its input")
    return 1.0 if value > 0 else -1.0


def design_pi(A, B, C, D, period: float, phase_margin: float = 60.0, gain_margin_db: float = 6.0,
              delay_factor: float = 1.5) -> PIDesign:
    """The passive PI of the most integral gain that keeps the margins for the plant
    (A, B, C, D) (first input and output) with the network's delay at ``period`` (see the
    module docstring); DesignError if none."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    B, C, D = B[:, :1], C[:1], D[:1, :1]
    sign = plant_sign(A, B, C, D)
    return _design(A, B, C, D, sign, period, phase_margin, gain_margin_db, delay_factor)


def _design(A, B, C, D, sign, period, phase_margin, gain_margin_db, delay_factor) -> PIDesign:
    tau = delay_factor * period
    w = np.logspace(-4, math.log10(20 * math.pi / period), 2000)
    P = sign * _response(A, B, C, D, w) * np.exp(-1j * w * tau)
    best_any = (-math.inf, 0.0, 0.0)

    def attempt(wc):
        """Of the PI corners at crossover ``wc`` that meet the margins, the one of the largest
        K_i (the most low-frequency gain: tracking), else None."""
        nonlocal best_any
        Pc = np.interp(wc, w, P.real) + 1j * np.interp(wc, w, P.imag)
        if not abs(Pc) > 0:
            return None
        found = None
        for r in RATIOS:
            wi = wc / r
            kp = 1.0 / (abs(Pc) * abs(1 + wi / (1j * wc)))
            ki = kp * wi
            pm, gm_db, wgc = grid_margins((kp + ki / (1j * w)) * P, w)
            score = min(pm / phase_margin, gm_db / gain_margin_db)
            meets = pm >= phase_margin and gm_db >= gain_margin_db
            if meets or score > best_any[0]:
                stable = _stable(A, B, C, D, sign, kp, ki, tau)
                if meets and stable and (found is None or ki > found.ki):
                    found = PIDesign(float(kp), float(ki), sign, float(wgc), float(pm), float(gm_db), tau, period)
                if stable and score > best_any[0]:  # margins count only for a stable loop
                    best_any = (score, pm, gm_db)
        return found

    # the most integral gain that meets the margins, over every crossover (descending, so a
    # tie goes to the wider bandwidth)
    found = None
    for wc in np.logspace(-3, math.log10(math.pi / tau), 160)[::-1]:
        candidate = attempt(wc)
        if candidate is not None and (found is None or candidate.ki > found.ki):
            found = candidate
    if found is not None:
        return found
    if best_any[0] == -math.inf:
        raise DesignError(f"no passive PI stabilizes the loop with the network's delay of {tau * 1e3:.3g} ms "
                          f"(1.5 sampling periods)")
    raise DesignError(f"no passive PI keeps a {phase_margin:g}° phase margin and {gain_margin_db:g} dB gain margin "
                      f"with the network's delay of {tau * 1e3:.3g} ms (best: phase margin {best_any[1]:.0f}°, "
                      f"gain margin {best_any[2]:.1f} dB)")


def _response(A, B, C, D, w) -> np.ndarray:
    """P(jω) = C (jωI − A)⁻¹ B + D on the grid (first input and output)."""
    n = A.shape[0]
    if not n:
        return np.full(len(w), D[0, 0], complex)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:  # diagonalizable: one solve for the whole grid
        cv, vb = (C[:1] @ V)[0], np.linalg.solve(V, B[:, :1])[:, 0]
        return (cv * vb / (1j * w[:, None] - lam)).sum(axis=1) + D[0, 0]
    return np.array([(C[:1] @ np.linalg.solve(1j * x * np.eye(n) - A, B[:, :1]))[0, 0] for x in w]) + D[0, 0]


def grid_margins(L: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """(phase margin °, gain margin dB, gain crossover rad/s) of the loop response ``L`` on
    the grid ``w``: the smallest over every crossing of |L| = 1 and of the phase through
    −180° (mod 360°, the phase unwrapped from the lowest frequency); inf where none."""
    mag, ph = np.abs(L), np.unwrap(np.angle(L))
    pm, wgc = math.inf, math.nan
    for i in np.nonzero((mag[:-1] - 1) * (mag[1:] - 1) < 0)[0]:
        f = math.log(mag[i]) / (math.log(mag[i]) - math.log(mag[i + 1]))
        deg = math.degrees(ph[i] + f * (ph[i + 1] - ph[i]))
        margin = (deg + 180.0) % 360.0
        if margin > 180.0:
            margin -= 360.0
        if margin < pm:
            pm, wgc = margin, float(w[i] * (w[i + 1] / w[i]) ** f)
    turns = np.floor((ph + math.pi) / (2 * math.pi))
    gm = math.inf
    for i in np.nonzero(turns[:-1] != turns[1:])[0]:
        gm = min(gm, -20 * math.log10(max(mag[i], mag[i + 1])))
    return pm, gm, wgc


def _stable(A, B, C, D, sign, kp, ki, tau) -> bool:
    """The closed loop with the delay as a 6th-order Padé approximant has its poles in the
    open left half-plane — those the reference reaches and the output sees (``minreal``): a
    plant zero at the origin cancels the PI's integrator into a mode at 0 that stays hidden,
    as the continuous loop's analysis treats it (:mod:`cosim.analysis.closed_loop`)."""
    import control as ct

    plant = ct.ss(A, sign * B, C, sign * D) if A.shape[0] else ct.ss([], [], [], sign * D)
    delay = ct.ss(ct.tf(*ct.pade(tau, 6)))
    loop = ct.ss(ct.tf([kp, ki], [1.0, 0.0])) * plant * delay
    closed = ct.feedback(loop, 1)
    poles = np.linalg.eigvals(np.asarray(closed.A)) if closed.nstates else np.array([])
    if np.all(poles.real < -1e-9):
        return True
    seen = ct.minreal(closed, verbose=False)
    poles = np.linalg.eigvals(np.asarray(seen.A)) if seen.nstates else np.array([])
    return bool(np.all(poles.real < -1e-9))


def margins_at(A, B, C, D, design: PIDesign, period: float, delay_factor: float = 1.5) -> tuple[float, float]:
    """(phase margin °, gain margin dB) of the designed loop with the delay of ``period``."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    w = np.logspace(-4, math.log10(20 * math.pi / period), 2000)
    L = (design.kp + design.ki / (1j * w)) * design.sign * _response(A, B, C, D, w) * np.exp(-1j * w * delay_factor * period)
    pm, gm, _ = grid_margins(L, w)
    return pm, gm


def holds_up_to(A, B, C, D, design: PIDesign, max_period: float, delay_factor: float = 1.5) -> float:
    """The longest sampling period in [T₀, ``max_period``] up to which the designed gains keep
    the continuous loop with that period's delay stable — positive phase and gain margins —
    on a log grid of 40 periods. (The margins of the design hold at T₀; a longer T only adds
    delay, so without wave variables the loop loses them gradually and then its stability.)"""
    ok = design.period
    for T in np.logspace(math.log10(design.period), math.log10(max(max_period, design.period)), 40)[1:]:
        pm, gm = margins_at(A, B, C, D, design, T, delay_factor)
        if pm <= 0 or gm <= 0:
            break
        ok = float(T)
    return ok

"""Analytical models the packet-level simulator is checked against.

* :func:`bianchi` — saturation throughput of the 802.11 DCF, G. Bianchi, "Performance
  analysis of the IEEE 802.11 distributed coordination function", IEEE JSAC 18(3),
  535–547, 2000 (eqs. 7, 9, 13), optionally with a finite retry limit (H. Wu, Y. Peng,
  K. Long, S. Cheng, J. Ma, "Performance of reliable transport protocol over IEEE 802.11
  wireless LAN: analysis and enhancement", IEEE INFOCOM 2002): the backoff chain then has
  one stage per allowed attempt and restarts at stage 0 after the last.
* :func:`single_station_throughput` — one saturated station alone (no collisions).
* :func:`dcf_capacity`, :func:`slot_capacity` — the payload bit/s one link of a collision
  domain can count on under DCF (Bianchi, with the MAC's own options) and under the
  slotted max-weight MAC (one packet per slot): the calibrated capacities of the network model.
* :func:`md1_wait`, :func:`mg1_wait` — Pollaczek–Khinchine mean waiting time in queue.

The frame durations are built from the same constants as :mod:`network.dcf`
(:mod:`network.phy80211`), so a comparison tests the MAC's logic, not its constants.
"""

from __future__ import annotations

import math

from scipy.optimize import brentq

from .phy80211 import (ACK_BYTES, BASIC_RATE, CTS_BYTES, CW_MAX, CW_MIN, DATA_RATE, MAC_HEADER_BYTES, PLCP_HEADER_BITS,
                       PLCP_RATE, PREAMBLE_BITS, RTS_BYTES, SHORT_RETRY_LIMIT, SIFS, SLOT, Timing)


def _airtimes(timing: Timing | int, data_rate: float, basic_rate: float) -> tuple[int, float, float, float, float]:
    """(payload bytes, DATA, ACK, RTS, CTS airtimes) [s] of a Timing or a payload size."""
    if isinstance(timing, Timing):
        payload, data_rate, basic_rate = timing.payload_bytes, timing.data_rate, timing.basic_rate
    else:
        payload = int(timing)
    plcp = (PREAMBLE_BITS + PLCP_HEADER_BITS) / PLCP_RATE
    data = plcp + 8 * (MAC_HEADER_BYTES + payload) / data_rate
    return payload, data, plcp + 8 * ACK_BYTES / basic_rate, plcp + 8 * RTS_BYTES / basic_rate, plcp + 8 * CTS_BYTES / basic_rate


def bianchi_tau(p: float, w: int, m: int, attempts: int | None = None) -> float:
    """Attempt probability τ per generic slot of a station whose attempts fail with prob. ``p``.

    Backoff stage i draws uniformly from {0 … W_i − 1}, W_i = 2^min(i, m)·W. With unlimited
    attempts this is Bianchi's eq. 7, τ = 2(1−2p) / ((1−2p)(W+1) + pW(1−(2p)^m)); with at most
    ``attempts`` transmissions per packet it is the renewal ratio Σ_i p^i / Σ_i p^i (W_i+1)/2
    over stages i = 0 … attempts−1 (Wu et al. 2002). Both are written as finite sums so that
    p = 1/2 is not a special case.
    """
    if attempts is None:
        # Σ_{i<m} (2p)^i, then the tail in stage m: the closed form of eq. 7 rearranged
        s = sum((2 * p) ** i for i in range(m))
        denominator = w * (1 - p) * s + w * (2 * p) ** m + 1
        return 2.0 / denominator
    if attempts < 1:
        raise ValueError(f"attempts must be >= 1, got {attempts}")
    num = den = 0.0
    for i in range(attempts):
        q = p ** i
        num += q
        den += q * (w * 2 ** min(i, m) + 1) / 2
    return num / den


def bianchi(n: int, timing: Timing | int, cw_min: int = CW_MIN, m: int | None = None, retry_limit: int | None = None, *,
            cw_max: int = CW_MAX, data_rate: float = DATA_RATE, basic_rate: float = BASIC_RATE, slot: float = SLOT,
            sifs: float = SIFS, delay: float = 0.0, access: str = "basic", collision_ifs: str = "eifs") -> dict:
    """Saturation throughput of ``n`` always-backlogged stations all in range of each other.

    ``timing`` is a :class:`~network.phy80211.Timing` or the payload size in bytes (then
    ``data_rate`` / ``basic_rate`` give the rates). W = ``cw_min`` + 1 and m =
    log2((``cw_max`` + 1)/W) unless ``m`` is given. ``retry_limit`` is the maximum number of
    transmissions of a packet, with the meaning of :class:`~network.dcf.DCF`'s
    ``short_retry_limit`` (ns-2's and the standard's: 7 → at most 7 attempts); None = no limit
    (Bianchi's original chain). ``delay`` is the propagation delay δ.

    Solves τ(p) (:func:`bianchi_tau`) with p = 1 − (1 − τ)^(n−1) by Brent's method, then
    S = P_s P_tr E[P] / ((1 − P_tr) σ + P_tr P_s T_s + P_tr (1 − P_s) T_c)   (eq. 13), with

    * basic access: T_s = DATA + SIFS + δ + ACK + DIFS + δ, where DATA = PLCP + MAC header +
      payload airtime (eq. 17 with H = PLCP + MAC header);
    * ``access="rts"``: T_s = RTS + SIFS + δ + CTS + SIFS + δ + DATA + SIFS + δ + ACK + DIFS + δ;
    * T_c = (DATA or RTS) + δ + EIFS, EIFS = SIFS + ACK + DIFS (``collision_ifs="eifs"``, what
      :class:`~network.dcf.DCF` does: the stations that saw the collision defer EIFS, and the
      colliders resume at the same instant); ``"difs"`` gives Bianchi's own T_c = frame + DIFS + δ.

    Returns tau, p, throughput_bps (payload bits per second), packets_per_s, P_tr, P_s, T_s,
    T_c, slot_mean (the mean generic slot), W, m.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if access not in ("basic", "rts"):
        raise ValueError(f"access must be 'basic' or 'rts', got {access!r}")
    if collision_ifs not in ("eifs", "difs"):
        raise ValueError(f"collision_ifs must be 'eifs' or 'difs', got {collision_ifs!r}")
    w = cw_min + 1
    if m is None:
        m = round(math.log2((cw_max + 1) / w))
    payload, data, ack, rts, cts = _airtimes(timing, data_rate, basic_rate)
    difs = sifs + 2 * slot
    eifs = sifs + ack + difs

    def p_of(tau: float) -> float:
        return 1.0 - (1.0 - tau) ** (n - 1)

    if n == 1:
        p = 0.0
    else:
        p = brentq(lambda q: q - p_of(bianchi_tau(q, w, m, retry_limit)), 0.0, 1.0 - 1e-12, xtol=1e-15, rtol=1e-14)
    tau = bianchi_tau(p, w, m, retry_limit)

    if access == "basic":
        t_s = data + sifs + delay + ack + difs + delay
        first = data
    else:
        t_s = rts + sifs + delay + cts + sifs + delay + data + sifs + delay + ack + difs + delay
        first = rts
    t_c = first + delay + (eifs if collision_ifs == "eifs" else difs)

    p_tr = 1.0 - (1.0 - tau) ** n
    p_s = n * tau * (1.0 - tau) ** (n - 1) / p_tr
    slot_mean = (1.0 - p_tr) * slot + p_tr * p_s * t_s + p_tr * (1.0 - p_s) * t_c
    bits = 8 * payload
    s = p_s * p_tr * bits / slot_mean
    return {"tau": tau, "p": p, "throughput_bps": s, "packets_per_s": s / bits if bits else 0.0, "P_tr": p_tr, "P_s": p_s,
            "T_s": t_s, "T_c": t_c, "slot_mean": slot_mean, "W": w, "m": m}


def single_station_throughput(timing: Timing | int, cw_min: int = CW_MIN, *, data_rate: float = DATA_RATE,
                              basic_rate: float = BASIC_RATE, slot: float = SLOT, sifs: float = SIFS,
                              delay: float = 0.0) -> float:
    """Payload bit/s of one saturated station alone: one packet per DIFS + mean backoff + DATA + SIFS + ACK.

    With no contender every attempt succeeds, and each exchange is followed by a (post-)
    backoff of uniform{0 … CWmin} slots (mean CWmin/2 = 15.5 slots), so the cycle is
    DIFS + (CWmin/2)·σ + DATA + δ + SIFS + ACK + δ.
    """
    payload, data, ack, _, _ = _airtimes(timing, data_rate, basic_rate)
    difs = sifs + 2 * slot
    cycle = difs + cw_min / 2 * slot + data + delay + sifs + ack + delay
    return 8 * payload / cycle


def dcf_capacity(n: int, payload_bytes: int, *, cw_min: int = CW_MIN, cw_max: int = CW_MAX,
                 retry_limit: int | None = SHORT_RETRY_LIMIT, data_rate: float = DATA_RATE, basic_rate: float = BASIC_RATE,
                 rts_threshold: int | None = None) -> float:
    """Bianchi's saturation payload throughput S(n) [bit/s] of ``n`` stations sharing one channel.

    The options are :class:`~network.dcf.DCF`'s: basic access unless the MAC frame
    (MAC header + payload) exceeds ``rts_threshold`` (then RTS/CTS, as the MAC decides per
    frame); ``retry_limit`` is the short retry limit (collisions hit the DATA frame, or the
    RTS). Time-shared by the n stations' links, S(n) is what the domain carries in total.
    """
    access = "rts" if rts_threshold is not None and MAC_HEADER_BYTES + payload_bytes > rts_threshold else "basic"
    return bianchi(n, payload_bytes, cw_min=cw_min, cw_max=cw_max, retry_limit=retry_limit, data_rate=data_rate,
                   basic_rate=basic_rate, access=access)["throughput_bps"]


def slot_capacity(payload_bytes: int, data_rate: float = DATA_RATE) -> float:
    """One payload per slot of :class:`~network.maxweight.MaxWeight`: 8·payload / DATA airtime
    [bit/s], the slot being one data frame (PLCP + MAC header + payload), no ACK, no backoff."""
    return 8 * payload_bytes / Timing(payload_bytes, data_rate).data


def md1_wait(rho: float, service: float) -> float:
    """Mean waiting time in queue of M/D/1 (Pollaczek–Khinchine): ρS / (2(1 − ρ)); inf if ρ ≥ 1."""
    if rho < 0 or service < 0:
        raise ValueError(f"rho and service must be >= 0, got {rho}, {service}")
    if rho >= 1:
        return math.inf
    return rho * service / (2 * (1 - rho))


def mg1_wait(lam: float, es: float, es2: float) -> float:
    """Mean waiting time in queue of M/G/1 (Pollaczek–Khinchine): λE[S²] / (2(1 − λE[S])); inf if λE[S] ≥ 1."""
    if lam < 0 or es < 0 or es2 < 0:
        raise ValueError(f"lam, es and es2 must be >= 0, got {lam}, {es}, {es2}")
    rho = lam * es
    if rho >= 1:
        return math.inf
    return lam * es2 / (2 * (1 - rho))

"""Per-link and network-wide figures of a run of the packet network."""

from __future__ import annotations

import math


def _num(x: float | None, digits: int = 10) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def link_summary(link, duration: float, queued: int = 0) -> dict:
    d = link.stats.delays
    return {
        "name": link.name,
        "sent": link.stats.sent,
        "delivered": link.stats.delivered,
        "dropped": link.stats.lost,
        "dropped_by_reason": dict(sorted(link.stats.dropped.items())),
        "queued": queued,  # still on the link at the end: sent = delivered + dropped + queued
        "delay_mean": _num(d.mean) if d.count else None,
        "delay_p95": _num(d.quantile(0.95)) if d.count else None,   # within 0.1 % (network.sketch)
        "delay_max": _num(d.max) if d.count else None,
        "queue_mean": _num(link.queue.mean_len(duration)),
        "queue_max": link.queue.max_len,
        "attempts": link.attempts,
        "busy_time": _num(link.busy_time),
        "price": _num(link.price),
    }


def network_summary(network, duration: float) -> dict:
    """Links that carried traffic, the MAC's airtime fraction and counters."""
    mac = network.mac
    airtime = mac.airtime_fraction(duration) if hasattr(mac, "airtime_fraction") else (
        mac.airtime / duration if duration > 0 else None)
    return {
        "mac": type(mac).__name__.lower(),
        "airtime": _num(airtime),
        "links": [link_summary(l, duration, network.queued(l)) for l in network.link_list if l.stats.sent],
        "in_network": network.in_network(),
    }

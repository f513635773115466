"""The experiment's packet network on ns-3 (:mod:`network.ns3`): the network study of
``cosim network --backend ns3``, side by side with the Python network's.

The same topology, ranges, data and basic rates, packet size, queue limit, DCF parameters
and routes (the Python network's shortest paths, or the experiment's ``routes``) as
``kind: packet`` with ``mac: dcf``; the loops' instants and phases as
:func:`cosim.federates.packet_network.network_study` sends them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.errors import ConfigError
from cosim.scenario.experiment import Experiment
from cosim.scenario.network_checks import build_topology, check_nodes, positions

EXTRA = "ns-3 is not installed: pip install -e '.[ns3]' (PyPI ns3 3.44)"


def ns3_network(experiment: Experiment, seed: int):
    """An :class:`network.ns3.Ns3Network` of the experiment; ConfigError where it does not fit."""
    spec = experiment.network
    if spec.kind != "packet" or spec.mac != "dcf":
        raise ConfigError("network: the ns-3 backend runs kind: packet with mac: dcf (802.11b DCF)")
    if spec.cs_range != spec.tx_range:
        raise ConfigError(f"network.cs_range: {spec.cs_range:g} m; the ns-3 backend models cs_range = tx_range only")
    if spec.loss.model != "none" and not (spec.loss.model == "bernoulli" and spec.loss.p == 0):
        raise ConfigError("network.loss: the ns-3 backend has no channel-loss model yet; expected model: none")
    try:
        from network.ns3 import Ns3Network
    except ImportError:
        raise ConfigError(EXTRA) from None
    d = spec.dcf
    try:
        return Ns3Network(positions(spec), spec.tx_range, spec.capacity, d.basic_rate, spec.queue_limit, d.cw_min, d.cw_max,
                          d.short_retry_limit, d.long_retry_limit, d.rts_threshold, seed)
    except ImportError:
        raise ConfigError(EXTRA) from None
    except ValueError as e:
        raise ConfigError(f"network.capacity: {e}") from None


def ns3_network_study(experiment: Experiment, periods: list[float], duration: float | None = None) -> list[dict[str, Any]]:
    """:func:`cosim.federates.packet_network.network_study` on ns-3: the same rows."""
    from cosim.federates.sampling import loop_phase

    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    duration = duration or experiment.duration
    rows = []
    for T in periods:
        net = ns3_network(experiment, experiment.seed)
        try:
            flows = []
            for i, loop in enumerate(experiment.loops):
                phase = loop_phase(loop.sampling.phase, T, experiment.seed, i)
                for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                                       (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
                    flow = net.add_flow(name, topology.route(src, dst, spec.routes.get(name)))
                    if phase:
                        net.send_at(0.0, flow, 0, spec.packet_size)  # t = 0, the loop's first instant
                    net.send_periodic(flow, T + phase if phase else 0.0, T, duration, spec.packet_size, seq0=1 if phase else 0)
                    flows.append(flow)
            net.run(duration)
            fates = net.fates()
            airtime = net.airtime(duration)
            in_network = net.in_network
        finally:
            net.close()
        delays = np.array([at - sent for _, _, sent, at, reason in fates if reason is None])
        per_flow = {f.index: {"delivered": [], "lost": 0} for f in flows}
        for index, _, sent, at, reason in fates:
            if reason is None:
                per_flow[index]["delivered"].append(at - sent)
            else:
                per_flow[index]["lost"] += 1
        sent = len(fates) + in_network
        lost = sum(v["lost"] for v in per_flow.values())
        rows.append({
            "period": T,
            "utilization": len(flows) * 8 * spec.packet_size / T / spec.capacity,
            "airtime": airtime,
            "delay_mean": float(delays.mean()) if delays.size else None,
            "delay_p95": float(np.percentile(delays, 95)) if delays.size else None,
            "delay_max": float(delays.max()) if delays.size else None,
            "loss": lost / sent if sent else None,
            "sent": sent,
            "delivered": int(delays.size),
            "in_network": in_network,
            "flows": {f.name: {"delay_mean": float(np.mean(v["delivered"])) if v["delivered"] else None,
                               "loss": v["lost"] / (len(v["delivered"]) + v["lost"]) if v["delivered"] or v["lost"] else None}
                      for f in flows for v in (per_flow[f.index],)},
        })
    return rows

"""Network events on a timeline: nodes that go down and come back, move, loss bursts, rate steps.

A :class:`Fault` happens to the physics at once — a node that goes down neither sends nor
receives from that instant, a node that moves is heard (and hears) from where it is now, a
loss burst replaces the links' loss models until it ends, a rate step changes every frame's
duration — and routing learns of it ``detection`` seconds later (a link-state protocol's
hello interval): then every flow's route is recomputed on the links that are up, packets
queued on links that are down are dropped ``link down``, and a flow with no path drops its
packets ``no route`` and records the interval (``Flow.unreachable``). Until then senders
keep trying links that are gone, as real ones do, and lose packets at the retry limit.

:func:`schedule` puts the events on the network's own event kernel, so a co-simulation
that advances the network (the RTI's packet federate) meets them in time order with its
packets; ``on_event(t, kind, detail)`` is told of each change and of each rerouting.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from .links import LossModel

DOWN, UP, MOVE, LOSS, LOSS_END, RATE, REROUTE = "down", "up", "move", "loss", "loss end", "rate", "reroute"


@dataclass(frozen=True)
class Fault:
    """One event: at ``at`` s, ``kind`` — ``down``/``up`` ``node``; ``move`` ``node`` to
    ``position``; ``loss`` on ``links`` (None: every link) until ``until``, each link's loss
    drawn from ``loss(link)``; ``rate`` (bit/s) until ``until`` (None: for good)."""

    at: float
    kind: str
    node: str | None = None
    position: tuple[float, float] | None = None
    links: tuple[tuple[str, str], ...] | None = None
    loss: Callable | None = field(default=None, compare=False)
    loss_model: tuple | None = field(default=None, compare=False)  # (model, its parameters): for ns-3's glue
    rate: float | None = None
    until: float | None = None


def schedule(network, faults: list[Fault], detection: float = 1.0,
             on_event: Callable[[float, str, dict], None] | None = None) -> None:
    """Apply ``faults`` to ``network`` at their times; routing follows ``detection`` s later."""
    sim = network.sim
    base_rate = getattr(network.mac, "data_rate", None)
    saved: dict = {}  # link → its loss model before a burst

    def tell(kind: str, **detail) -> None:
        if on_event is not None:
            on_event(sim.now, kind, detail)

    def reroute() -> None:
        changed = network.reroute()
        tell(REROUTE, flows={f.name: list(f.path) for f in changed},
             unreachable=sorted(f.name for f in network.flows if not f.route))

    def targets(fault: Fault):
        if fault.links is None:
            return list(network.link_list)
        return [network.links[key] for key in fault.links if key in network.links]

    def apply(fault: Fault) -> None:
        if fault.kind == DOWN:
            network.node_down(fault.node)
            tell(DOWN, node=fault.node)
        elif fault.kind == UP:
            network.node_up(fault.node)
            tell(UP, node=fault.node)
        elif fault.kind == MOVE:
            network.move(fault.node, fault.position)
            tell(MOVE, node=fault.node, position=list(fault.position))
        elif fault.kind == LOSS:
            links = targets(fault)
            for link in links:
                saved.setdefault(link, link.loss)
                link.loss = fault.loss(link)
            sim.schedule(fault.until, end_loss, links, fault.links is None)
            tell(LOSS, links=None if fault.links is None else [l.name for l in links], until=fault.until)
            return  # the routes stay: a lossy link is still a link
        elif fault.kind == RATE:
            network.set_data_rate(fault.rate)
            if fault.until is not None:
                sim.schedule(fault.until, end_rate)
            tell(RATE, rate=fault.rate, until=fault.until)
            return
        sim.schedule(sim.now + detection, reroute)

    def end_loss(links, every: bool) -> None:
        for link in links:
            link.loss = saved.pop(link, LossModel())
        tell(LOSS_END, links=None if every else [l.name for l in links])

    def end_rate() -> None:
        network.set_data_rate(base_rate)
        tell(RATE, rate=base_rate, until=None)

    for fault in sorted(faults, key=lambda f: f.at):
        sim.schedule(fault.at, apply, fault)

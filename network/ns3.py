"""The same wireless network on ns-3 (PyPI ``ns3``, Python bindings through cppyy).

:class:`Ns3Network` builds, from the parameters the Python network takes, an IEEE 802.11b
ad hoc network: non-QoS DCF, a constant-rate manager at the data rate (control frames at
the basic rate), the range propagation model at the transmission (= interference) range,
static host routes along the given paths, UDP datagrams whose MAC frames carry the payload
size (the datagram is ``HEADERS`` = 36 bytes shorter: LLC/SNAP, IPv4, UDP), the neighbour
(ARP) caches filled before the first packet, the MAC queue at ``queue_limit`` packets with
its 500 ms lifetime lifted and no traffic-control queue above it, and every random stream
fixed from ``seed``. Its packet bookkeeping is C++ compiled in-process (``cppyy.cppdef``):
no Python runs per packet event, only once per :meth:`Ns3Network.run`.

A packet's fate: delivered (with its delay), or dropped with the Python network's reason —
``queue full`` (the MAC queue refused it), ``retry limit`` (the MAC gave up), ``no route``
(the IP layer had none). Airtime is the union of every node's PHY transmit intervals.

ns-3 keeps one simulator per process: build one network, run it, :meth:`~Ns3Network.close`
(``Simulator::Destroy``) before the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

QUEUE_FULL, RETRY_LIMIT, NO_ROUTE = "queue full", "retry limit", "no route"  # as network.links' reasons
# LLC/SNAP (8) + IPv4 (20) + UDP (8) bytes: a packet of `size` bytes is a UDP datagram of
# size − HEADERS, so that the MAC frame carries `size` bytes as the Python network's does
HEADERS = 36
_REASONS = {-1: None, 0: QUEUE_FULL, 1: RETRY_LIMIT, 2: NO_ROUTE}
_RATES = {1e6: "DsssRate1Mbps", 2e6: "DsssRate2Mbps", 5.5e6: "DsssRate5_5Mbps", 11e6: "DsssRate11Mbps"}

_GLUE = r"""
#include "ns3/core-module.h"
#include "ns3/network-module.h"
#include "ns3/internet-module.h"
#include "ns3/wifi-module.h"
#include "ns3/mobility-module.h"
#include "ns3/traffic-control-module.h"
#include "ns3/default-simulator-impl.h"
#include <algorithm>
#include <limits>
#include <string>
#include <unordered_map>
#include <vector>

namespace cosim_ns3 {
using namespace ns3;

// the time of the simulator's next event: DefaultSimulatorImpl keeps its queue private and
// has no accessor; an explicit instantiation may name a private member (C++ [temp.spec])
struct EventsOf { typedef Ptr<Scheduler> DefaultSimulatorImpl::*type; friend type Member(EventsOf); };
template <typename Tag, typename Tag::type M> struct Expose { friend typename Tag::type Member(Tag) { return M; } };
template struct Expose<EventsOf, &DefaultSimulatorImpl::m_events>;

inline double NextEventTime() {  // [s]; +inf when nothing is scheduled
  Ptr<DefaultSimulatorImpl> impl = DynamicCast<DefaultSimulatorImpl>(Simulator::GetImplementation());
  Ptr<Scheduler> events = PeekPointer(impl)->*Member(EventsOf());
  if (events->IsEmpty()) return std::numeric_limits<double>::infinity();
  return Time(events->PeekNext().key.m_ts).GetSeconds();
}

struct Fate { int flow; int seq; double sent; double at; int reason; };  // reason: -1 delivered, 0 queue full, 1 retry limit, 2 no route

class Net {
 public:
  NodeContainer nodes;
  NetDeviceContainer devices;
  Ipv4InterfaceContainer ifaces;
  std::vector<Ptr<Socket>> tx;
  std::vector<Ptr<Socket>> rx;
  std::unordered_map<uint64_t, Fate> inflight;  // by packet uid
  std::vector<Fate> fates;
  std::vector<std::pair<double, double>> air;   // PHY TX intervals of every node
  uint16_t port = 9000;
  bool haltOnFate = false;  // RunAhead: stop right after the event that settled a packet
  size_t settled = 0;

  void Build(const std::vector<double>& xs, const std::vector<double>& ys, double range, const std::string& rate,
             const std::string& basic, uint32_t queue, uint32_t cwMin, uint32_t cwMax, uint32_t ssrc, uint32_t slrc,
             uint32_t rts, uint32_t run) {
    RngSeedManager::SetSeed(1);
    RngSeedManager::SetRun(run);
    nodes.Create(xs.size());
    WifiHelper wifi;
    wifi.SetStandard(WIFI_STANDARD_80211b);
    wifi.SetRemoteStationManager("ns3::ConstantRateWifiManager", "DataMode", StringValue(rate), "ControlMode", StringValue(basic),
                                 "RtsCtsThreshold", UintegerValue(rts));
    YansWifiChannelHelper channel;
    channel.SetPropagationDelay("ns3::ConstantSpeedPropagationDelayModel");
    channel.AddPropagationLoss("ns3::RangePropagationLossModel", "MaxRange", DoubleValue(range));
    YansWifiPhyHelper phy;
    phy.SetChannel(channel.Create());
    WifiMacHelper mac;
    mac.SetType("ns3::AdhocWifiMac", "QosSupported", BooleanValue(false));
    devices = wifi.Install(phy, mac, nodes);
    MobilityHelper mobility;
    Ptr<ListPositionAllocator> positions = CreateObject<ListPositionAllocator>();
    for (size_t i = 0; i < xs.size(); ++i) positions->Add(Vector(xs[i], ys[i], 0.0));
    mobility.SetPositionAllocator(positions);
    mobility.SetMobilityModel("ns3::ConstantPositionMobilityModel");
    mobility.Install(nodes);
    InternetStackHelper internet;
    internet.Install(nodes);
    Ipv4AddressHelper addresses;
    addresses.SetBase("10.1.0.0", "255.255.0.0");
    ifaces = addresses.Assign(devices);
    TrafficControlHelper tc;
    tc.Uninstall(devices);  // the MAC queue is the interface queue, as in the Python network
    for (uint32_t i = 0; i < devices.GetN(); ++i) {
      Ptr<WifiNetDevice> d = DynamicCast<WifiNetDevice>(devices.Get(i));
      Ptr<WifiMac> m = d->GetMac();
      Ptr<Txop> txop = m->GetTxop();
      txop->SetMinCw(cwMin);
      txop->SetMaxCw(cwMax);
      m->SetFrameRetryLimit(rts < 4692 ? slrc : ssrc);  // dot11ShortRetryLimit for frames sent without RTS
      Ptr<WifiMacQueue> q = txop->GetWifiMacQueue();
      q->SetMaxSize(QueueSize(std::to_string(queue) + "p"));
      q->SetMaxDelay(Seconds(1e9));
      q->TraceConnectWithoutContext("DropBeforeEnqueue", MakeCallback(&Net::QueueDropped, this));
      m->TraceConnectWithoutContext("DroppedMpdu", MakeCallback(&Net::MacDropped, this));
      m->TraceConnectWithoutContext("MacTxDrop", MakeCallback(&Net::TcDropped, this));  // refused by the full MAC queue
      d->GetPhy()->GetState()->TraceConnectWithoutContext("State", MakeCallback(&Net::PhyState, this));
      // with no queue disc, a packet that finds the device queue stopped is dropped here (flow control)
      if (!nodes.Get(i)->GetObject<TrafficControlLayer>()->TraceConnectWithoutContext("TcDrop", MakeCallback(&Net::TcDropped, this)))
        NS_FATAL_ERROR("no TrafficControlLayer::TcDrop trace source");
      Ptr<Ipv4L3Protocol> ip = nodes.Get(i)->GetObject<Ipv4L3Protocol>();
      ip->TraceConnectWithoutContext("Drop", MakeCallback(&Net::IpDropped, this));
    }
    NeighborCacheHelper neighbours;
    neighbours.PopulateNeighborCache();
    wifi.AssignStreams(devices, 0);
  }

  void Route(uint32_t node, uint32_t dst, uint32_t next) {  // a host route at `node` towards `dst` via `next`
    Ipv4StaticRoutingHelper helper;
    Ptr<Ipv4StaticRouting> routing = helper.GetStaticRouting(nodes.Get(node)->GetObject<Ipv4>());
    routing->AddHostRouteTo(ifaces.GetAddress(dst), ifaces.GetAddress(next), 1);
  }

  int AddFlow(uint32_t src, uint32_t dst) {
    int flow = tx.size();
    uint16_t p = port++;
    Ptr<Socket> r = Socket::CreateSocket(nodes.Get(dst), UdpSocketFactory::GetTypeId());
    r->Bind(InetSocketAddress(Ipv4Address::GetAny(), p));
    r->SetRecvCallback(MakeCallback(&Net::Received, this));
    rx.push_back(r);
    Ptr<Socket> s = Socket::CreateSocket(nodes.Get(src), UdpSocketFactory::GetTypeId());
    s->Connect(InetSocketAddress(ifaces.GetAddress(dst), p));
    tx.push_back(s);
    return flow;
  }

  void Send(int flow, int seq, uint32_t bytes) {
    Ptr<Packet> p = Create<Packet>(bytes);
    double now = Simulator::Now().GetSeconds();
    inflight[p->GetUid()] = Fate{flow, seq, now, now, -1};
    if (tx[flow]->Send(p) < 0) Settle(p->GetUid(), 0);  // refused at the socket: the queue below is full
  }

  void SendPeriodic(int flow, double start, double period, double until, uint32_t bytes, int seq0) {
    int k = 0;
    for (double t = start; t < until; t = start + (++k) * period)
      Simulator::Schedule(Seconds(t) - Simulator::Now(), &Net::Send, this, flow, seq0 + k, bytes);
  }

  void SendAt(double t, int flow, int seq, uint32_t bytes) {  // now if t is within the 1 ns RunAhead may have gone past
    Time delay = Seconds(t) - Simulator::Now();
    Simulator::Schedule(delay.IsNegative() ? Seconds(0) : delay, &Net::Send, this, flow, seq, bytes);
  }

  void Settle(uint64_t uid, int reason) {
    auto it = inflight.find(uid);
    if (it == inflight.end()) return;
    Fate f = it->second;
    f.at = Simulator::Now().GetSeconds();
    f.reason = reason;
    fates.push_back(f);
    inflight.erase(it);
    if (haltOnFate) Simulator::Stop();
  }

  void Received(Ptr<Socket> socket) {
    Ptr<Packet> p;
    while ((p = socket->Recv())) Settle(p->GetUid(), -1);
  }

  void MacDropped(WifiMacDropReason reason, Ptr<const WifiMpdu> mpdu) {
    Settle(mpdu->GetPacket()->GetUid(), reason == WIFI_MAC_DROP_FAILED_ENQUEUE ? 0 : 1);
  }

  void QueueDropped(Ptr<const WifiMpdu> mpdu) { Settle(mpdu->GetPacket()->GetUid(), 0); }
  void TcDropped(Ptr<const Packet> p) { Settle(p->GetUid(), 0); }

  void IpDropped(const Ipv4Header&, Ptr<const Packet> p, Ipv4L3Protocol::DropReason reason, Ptr<Ipv4>, uint32_t) {
    Settle(p->GetUid(), reason == Ipv4L3Protocol::DROP_NO_ROUTE ? 2 : 0);
  }

  void PhyState(Time start, Time duration, WifiPhyState state) {
    if (state == WifiPhyState::TX) air.emplace_back(start.GetSeconds(), (start + duration).GetSeconds());
  }

  double Airtime(double until) {  // the union of the TX intervals within [0, until]
    std::sort(air.begin(), air.end());
    double total = 0.0, end = 0.0;
    for (const auto& interval : air) {
      double a = std::min(interval.first, until), b = std::min(interval.second, until);
      if (b <= end) continue;
      total += b - std::max(a, end);
      end = b;
    }
    return total;
  }

  uint32_t Queued() {
    uint32_t n = 0;
    for (uint32_t i = 0; i < devices.GetN(); ++i)
      n += DynamicCast<WifiNetDevice>(devices.Get(i))->GetMac()->GetTxop()->GetWifiMacQueue()->GetNPackets();
    return n;
  }

  void RunUntil(double t) {
    Simulator::Stop(Seconds(t) - Simulator::Now());
    Simulator::Run();
  }

  // every event before `limit` (at it too if `inclusive`), stopping after the first one that
  // settles a packet's fate; true if it stopped there (the caller hands the packet on and
  // asks again). A stop event 1 ns before or after `limit`: ns-3's resolution.
  bool RunAhead(double limit, bool inclusive) {
    size_t before = fates.size();
    Time stop = Seconds(limit) + NanoSeconds(inclusive ? 1 : -1);
    if (stop <= Simulator::Now() || NextEventTime() > stop.GetSeconds()) return false;
    haltOnFate = true;
    EventId e = Simulator::Stop(stop - Simulator::Now());
    Simulator::Run();
    haltOnFate = false;
    Simulator::Cancel(e);
    return fates.size() > before;
  }
};

inline void Destroy() { Simulator::Destroy(); }
}  // namespace cosim_ns3
"""

_loaded = None


def load():
    """cppyy's handle on the glue, compiled once per process; ImportError without ``ns3``."""
    global _loaded
    if _loaded is None:
        import cppyy
        from ns import ns  # noqa: F401 — loads ns-3's libraries into cppyy

        cppyy.cppdef(_GLUE)
        _loaded = cppyy.gbl.cosim_ns3
    return _loaded


@dataclass
class Ns3Flow:
    name: str
    index: int
    path: list[str]


class Ns3Network:
    """The network on ns-3; ``positions`` name → (x, y) in metres, rates in bit/s."""

    def __init__(self, positions: dict[str, tuple[float, float]], tx_range: float, data_rate: float, basic_rate: float,
                 queue_limit: int, cw_min: int, cw_max: int, short_retry_limit: int, long_retry_limit: int,
                 rts_threshold: int | None, seed: int) -> None:
        glue = load()
        import cppyy

        for rate in (data_rate, basic_rate):
            if rate not in _RATES:
                raise ValueError(f"{rate:g} bit/s is not an 802.11b rate: ns-3 has {', '.join(f'{r:g}' for r in _RATES)}")
        self.names = list(positions)
        self.index = {n: i for i, n in enumerate(self.names)}
        vec = cppyy.gbl.std.vector["double"]
        self.net = glue.Net()
        # RtsCtsThreshold: frames above it use RTS/CTS; None: never (the largest 802.11 MPDU is below 4692)
        self.net.Build(vec([float(positions[n][0]) for n in self.names]), vec([float(positions[n][1]) for n in self.names]),
                       float(tx_range), _RATES[data_rate], _RATES[basic_rate], queue_limit, cw_min, cw_max,
                       short_retry_limit, long_retry_limit, 4692 if rts_threshold is None else rts_threshold, seed)
        self.flows: list[Ns3Flow] = []
        self._routes: set[tuple[int, int]] = set()

    def add_flow(self, name: str, path: list[str]) -> Ns3Flow:
        """A flow along ``path`` (node names, source first): static host routes at every relay."""
        idx = [self.index[n] for n in path]
        dst = idx[-1]
        for here, nxt in zip(idx[:-1], idx[1:]):
            if nxt != dst and (here, dst) not in self._routes:
                self.net.Route(here, dst, nxt)
                self._routes.add((here, dst))
        flow = Ns3Flow(name, int(self.net.AddFlow(idx[0], dst)), list(path))
        self.flows.append(flow)
        return flow

    def send_periodic(self, flow: Ns3Flow, start: float, period: float, until: float, size: int, seq0: int = 0) -> None:
        """Packets of ``size`` bytes (the MAC payload) at start + k·period < until."""
        self.net.SendPeriodic(flow.index, start, period, until, self._datagram(size), seq0)

    def send_at(self, t: float, flow: Ns3Flow, seq: int, size: int) -> None:
        self.net.SendAt(t, flow.index, seq, self._datagram(size))

    @staticmethod
    def _datagram(size: int) -> int:
        if size <= HEADERS:
            raise ValueError(f"a {size}-byte packet cannot hold the {HEADERS} bytes of LLC, IP and UDP headers ns-3 adds")
        return size - HEADERS

    def run(self, until: float) -> None:
        self.net.RunUntil(until)

    def run_ahead(self, limit: float, inclusive: bool) -> bool:
        """Events before ``limit`` (and at it if ``inclusive``), halting after the first that
        settles a packet: True then (new entries in :meth:`fates`)."""
        return bool(self.net.RunAhead(limit, inclusive))

    def next_event_time(self) -> float:
        return float(load().NextEventTime())

    @property
    def now(self) -> float:
        import cppyy

        return float(cppyy.gbl.ns3.Simulator.Now().GetSeconds())

    def fates(self) -> list[tuple[int, int, float, float, str | None]]:
        """(flow, seq, sent, at, drop reason or None) of every packet whose fate is known."""
        return [(f.flow, f.seq, f.sent, f.at, _REASONS[f.reason]) for f in self.net.fates]

    def take_fates(self) -> list[tuple[int, int, float, float, str | None]]:
        """:meth:`fates` since the last call, forgotten here (bounded memory over a long run)."""
        out = self.fates()
        self.net.fates.clear()
        return out

    @property
    def in_network(self) -> int:
        return int(self.net.inflight.size())

    def airtime(self, until: float) -> float:
        return float(self.net.Airtime(until)) / until if until > 0 else math.nan

    def close(self) -> None:
        load().Destroy()

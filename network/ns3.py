"""The same wireless network on ns-3 (PyPI ``ns3``, Python bindings through cppyy).

:class:`Ns3Network` builds, from the parameters the Python network takes, an IEEE 802.11b
ad hoc network: non-QoS DCF, a constant-rate manager at the data rate (RTS, CTS and ACK
frames at the basic rate: the BSSBasicRateSet holds that rate alone), the range propagation model at the transmission (= interference) range
(with a carrier-sense range beyond it, :class:`TwoRangeLoss` in the glue), the Python
network's loss models per hop (``LinkLoss``), static host routes along the given paths, UDP datagrams whose MAC frames carry the payload
size (the datagram is ``HEADERS`` = 36 bytes shorter: LLC/SNAP, IPv4, UDP), the neighbour
(ARP) caches filled before the first packet, the MAC queue at ``queue_limit`` packets with
its 500 ms lifetime lifted and no traffic-control queue above it, and every random stream
fixed from ``seed``. Its packet bookkeeping is C++ compiled in-process (``cppyy.cppdef``):
no Python runs per packet event, only once per :meth:`Ns3Network.run`.

A packet's fate: delivered (with its delay), or dropped with the Python network's reason —
``queue full`` (the MAC queue refused it), ``retry limit`` (the MAC gave up), ``channel
loss`` (it did, after the loss model took its last attempt), ``no route`` (the IP layer had
none). Airtime is the union of every node's PHY transmit intervals. Each hop
(:class:`Ns3Link`) counts what the cross-layer algorithm reads off a Python link — packets
offered, hops delivered and their delays, MAC service time, DATA attempts, the μ_f of the
headers — and each packet carries, keyed by its uid, the sum of the prices of the hops it
went through, as the Python network's header does.

ns-3 keeps one simulator per process: build one network, run it, :meth:`~Ns3Network.close`
(``Simulator::Destroy``) before the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .clock import CausalityError

QUEUE_FULL, RETRY_LIMIT, NO_ROUTE, CHANNEL_LOSS, LINK_DOWN = (  # network.links'
    "queue full", "retry limit", "no route", "channel loss", "link down")

# LLC/SNAP (8) + IPv4 (20) + UDP (8) bytes: a packet of `size` bytes is a UDP datagram of
# size − HEADERS, so that the MAC frame carries `size` bytes as the Python network's does
HEADERS = 36
_REASONS = {-1: None, 0: QUEUE_FULL, 1: RETRY_LIMIT, 2: NO_ROUTE, 3: CHANNEL_LOSS, 4: LINK_DOWN}
_RATES = {1e6: "DsssRate1Mbps", 2e6: "DsssRate2Mbps", 5.5e6: "DsssRate5_5Mbps", 11e6: "DsssRate11Mbps"}
_NEVER = 2**63 - 1  # NextEventNs: nothing scheduled


def _ns(t: int) -> int:
    """A time handed to the glue: integer nanoseconds, ns-3's own (a float would be seconds)."""
    if type(t) is not int:
        raise TypeError(f"ns-3 times are integer nanoseconds, got {t!r}")
    return t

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
#include <map>
#include <set>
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
// the BSSBasicRateSet, which only grows through the manager's API (see Net::Build)
struct BasicRatesOf { typedef WifiModeList WifiRemoteStationManager::*type; friend type Member(BasicRatesOf); };
template struct Expose<BasicRatesOf, &WifiRemoteStationManager::m_bssBasicRateSet>;

inline int64_t NextEventNs() {  // INT64_MAX when nothing is scheduled
  Ptr<DefaultSimulatorImpl> impl = DynamicCast<DefaultSimulatorImpl>(Simulator::GetImplementation());
  Ptr<Scheduler> events = PeekPointer(impl)->*Member(EventsOf());
  if (events->IsEmpty()) return std::numeric_limits<int64_t>::max();
  return Time(events->PeekNext().key.m_ts).GetNanoSeconds();
}

inline int64_t NowNs() { return Simulator::Now().GetNanoSeconds(); }
inline Time FromNow(int64_t ns) { return NanoSeconds(ns) - Simulator::Now(); }  // the delay from now to ns (>= now)

// sent, at [ns]; reason: -1 delivered, 0 queue full, 1 retry limit, 2 no route, 3 channel loss (the retry
// limit reached by a frame the last attempt of which the channel lost), 4 link down (network
// events); price, first: the header's
// sum of the hops' prices, and the first hop's part of it
struct Fate { int flow; int seq; int64_t sent; int64_t at; int reason; double price; double first; };
// a packet in the network: its fate so far, its source's delay price μ_f, the hop it is on
// the carrier-sense range beyond the transmission range: a frame arrives at full power within
// `tx` (decoded), at `sensed` dBm out to `cs` (too weak to detect its preamble, strong enough
// to make the medium busy), and not at all beyond
class TwoRangeLoss : public PropagationLossModel {
 public:
  static TypeId GetTypeId() {
    static TypeId tid = TypeId("cosim_ns3::TwoRangeLoss").SetParent<PropagationLossModel>().AddConstructor<TwoRangeLoss>();
    return tid;
  }
  double tx = 0.0, cs = 0.0, sensed = -85.0;

 private:
  double DoCalcRxPower(double txPowerDbm, Ptr<MobilityModel> a, Ptr<MobilityModel> b) const override {
    double d = a->GetDistanceFrom(b);
    return d <= tx ? txPowerDbm : d <= cs ? sensed : -1000.0;
  }
  int64_t DoAssignStreams(int64_t) override { return 0; }
};

// the Python network's loss per transmission attempt: the PHY of each node hands every frame it
// decoded to this model (ns-3 3.44 passes the MSDU, without the MAC header), which asks the
// network whether it is a DATA frame of the hop to this node and whether the hop's loss
// model loses it (network.links' Bernoulli and Gilbert–Elliott, per link)
class LinkLoss : public ErrorModel {
 public:
  static TypeId GetTypeId() {
    static TypeId tid = TypeId("cosim_ns3::LinkLoss").SetParent<ErrorModel>().AddConstructor<LinkLoss>();
    return tid;
  }
  uint32_t node = 0;
  Callback<bool, uint32_t, uint64_t> lost;

 private:
  bool DoCorrupt(Ptr<Packet> packet) override { return packet->GetSize() > 0 && lost(node, packet->GetUid()); }
  void DoReset() override {}
};

struct InFlight { Fate fate; double mu; uint32_t hop; std::vector<uint32_t> path; };  // path: its own (routes change)
// a packet at a node, waiting or in the MAC's service: its DATA attempts, and the last of them the channel lost
struct Queued { int link; double offered; uint32_t attempts = 0, lostAttempt = 0; };
// what a link's interface queue measures for the cross-layer algorithm, as network.links.Link
struct LinkCounters {
  uint32_t src = 0, dst = 0;
  uint64_t sent = 0, delivered = 0, attempts = 0, dropped[5] = {0, 0, 0, 0, 0};
  double delaySum = 0.0, serviceTime = 0.0, price = 0.0;
  std::vector<double> muSeen;  // newest μ_f seen per flow (NaN: none yet)
  int chain = -1;  // Gilbert–Elliott state: -1 not drawn yet, 0 good, 1 bad
  int burst = 0;   // a loss burst on this link (network events): its model, as lossKind
  std::vector<double> burstParams;
  int burstChain = -1;
};

inline void Connect(Ptr<Object> o, const char* source, const CallbackBase& cb) {
  if (!o->TraceConnectWithoutContext(source, cb)) NS_FATAL_ERROR("no trace source " << source);
}

class Net {
 public:
  NodeContainer nodes;
  NetDeviceContainer devices;
  Ipv4InterfaceContainer ifaces;
  std::vector<Ptr<Socket>> tx;
  std::vector<Ptr<Socket>> rx;
  std::vector<std::vector<uint32_t>> paths;  // per flow, its nodes, source first
  std::unordered_map<uint64_t, InFlight> inflight;  // by packet uid
  std::vector<Fate> fates;
  std::vector<LinkCounters> links;
  std::map<std::pair<uint32_t, uint32_t>, int> linkOf;
  std::vector<std::unordered_map<uint64_t, Queued>> queued;  // per node, by packet uid
  std::vector<double> freeSince;  // per node: when its MAC's last packet left service
  std::vector<std::pair<double, double>> air;   // PHY TX intervals of every node
  int lossKind = 0;  // 0 none, 1 bernoulli, 2 Gilbert–Elliott
  std::vector<double> lossParams;
  int burstAll = 0;  // a loss burst on every link (network events)
  std::vector<double> burstAllParams;
  Ptr<UniformRandomVariable> uniform;
  uint16_t port = 9000;
  bool haltOnFate = false;  // RunAhead: stop right after the event that settled a packet

  void Build(const std::vector<double>& xs, const std::vector<double>& ys, double range, double csRange,
             const std::string& rate, const std::string& basic, uint32_t queue, uint32_t cwMin, uint32_t cwMax,
             uint32_t ssrc, uint32_t slrc, uint32_t rts, uint32_t run, int lossModel, const std::vector<double>& loss) {
    RngSeedManager::SetSeed(1);
    RngSeedManager::SetRun(run);
    nodes.Create(xs.size());
    queued.resize(xs.size());
    down.assign(xs.size(), 0);
    for (size_t i = 0; i < xs.size(); ++i) where.push_back(Vector(xs[i], ys[i], 0.0));
    txRange = range;
    freeSince.assign(xs.size(), 0.0);
    WifiHelper wifi;
    wifi.SetStandard(WIFI_STANDARD_80211b);
    wifi.SetRemoteStationManager("ns3::ConstantRateWifiManager", "DataMode", StringValue(rate), "ControlMode", StringValue(basic),
                                 "RtsCtsThreshold", UintegerValue(rts));
    YansWifiChannelHelper channel;
    channel.SetPropagationDelay("ns3::ConstantSpeedPropagationDelayModel");
    YansWifiPhyHelper phy;
    if (csRange > range) {
      Ptr<TwoRangeLoss> two = CreateObject<TwoRangeLoss>();
      two->tx = range;
      two->cs = csRange;
      Ptr<YansWifiChannel> ch = channel.Create();
      ch->SetPropagationLossModel(two);
      phy.SetChannel(ch);
      // TwoRangeLoss' -85 dBm: above RxSensitivity (-101 dBm: weaker signals never reach the
      // PHY), below the preamble detection's MinimumRssi (-82 dBm: not decoded), above the
      // energy-detection threshold: the medium is busy
      phy.Set("CcaEdThreshold", DoubleValue(-90.0));
    } else {
      channel.AddPropagationLoss("ns3::RangePropagationLossModel", "MaxRange", DoubleValue(range));
      phy.SetChannel(channel.Create());
    }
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
      Connect(q, "DropBeforeEnqueue", MakeCallback(&Net::QueueDropped, this).Bind(i));
      Connect(m, "DroppedMpdu", MakeCallback(&Net::MacDropped, this).Bind(i));
      Connect(m, "AckedMpdu", MakeCallback(&Net::HopAcked, this).Bind(i));
      Connect(m, "MacRx", MakeCallback(&Net::HopReceived, this).Bind(i));
      Connect(m, "MacTxDrop", MakeCallback(&Net::TcDropped, this).Bind(i));  // refused by the full MAC queue
      Connect(d->GetPhy()->GetState(), "State", MakeCallback(&Net::PhyState, this));
      Connect(d->GetPhy(), "PhyTxBegin", MakeCallback(&Net::TxBegin, this).Bind(i));
      // with no queue disc, a packet that finds the device queue stopped is dropped here (flow control)
      Connect(nodes.Get(i)->GetObject<TrafficControlLayer>(), "TcDrop", MakeCallback(&Net::TcDropped, this).Bind(i));
      Connect(nodes.Get(i)->GetObject<Ipv4L3Protocol>(), "Drop", MakeCallback(&Net::IpDropped, this).Bind(i));
    }
    // ACKs and CTSs at the basic rate, as the Python network (and ns-2) send them: ns-3 answers
    // at the highest rate of the BSSBasicRateSet not above the DATA's, and an ad hoc MAC makes
    // every mode basic when it first meets a peer (2 Mbit/s ACKs, 56 µs shorter). Meet every
    // peer now, then leave the basic rate alone in the set.
    for (uint32_t i = 0; i < devices.GetN(); ++i) {
      Ptr<WifiRemoteStationManager> m = DynamicCast<WifiNetDevice>(devices.Get(i))->GetRemoteStationManager();
      for (uint32_t j = 0; j < devices.GetN(); ++j) {
        if (j == i) continue;
        Mac48Address peer = Mac48Address::ConvertFrom(devices.Get(j)->GetAddress());
        m->AddAllSupportedModes(peer);
        m->RecordDisassociated(peer);  // no longer brand new: AdhocWifiMac adds nothing more
      }
      (PeekPointer(m)->*Member(BasicRatesOf())).clear();
      m->AddBasicMode(WifiMode(basic));
    }
    NeighborCacheHelper neighbours;
    neighbours.PopulateNeighborCache();
    int64_t stream = wifi.AssignStreams(devices, 0);
    lossKind = lossModel;
    lossParams = loss;
    uniform = CreateObject<UniformRandomVariable>();
    uniform->SetStream(stream);
    {  // (on every node: a loss burst may come; a frame nobody loses draws nothing)
      for (uint32_t i = 0; i < devices.GetN(); ++i) {
        Ptr<LinkLoss> em = CreateObject<LinkLoss>();
        em->node = i;
        em->lost = MakeCallback(&Net::Lost, this);
        DynamicCast<WifiNetDevice>(devices.Get(i))->GetPhy()->SetPostReceptionErrorModel(em);
      }
    }
  }

  void Route(uint32_t node, uint32_t dst, uint32_t next) {  // a host route at `node` towards `dst` via `next`
    Ipv4StaticRoutingHelper helper;
    Ptr<Ipv4StaticRouting> routing = helper.GetStaticRouting(nodes.Get(node)->GetObject<Ipv4>());
    routing->AddHostRouteTo(ifaces.GetAddress(dst), ifaces.GetAddress(next), 1);
  }

  int Link(uint32_t src, uint32_t dst) {  // the link src → dst, counted from now on
    auto key = std::make_pair(src, dst);
    auto it = linkOf.find(key);
    if (it != linkOf.end()) return it->second;
    links.emplace_back();
    links.back().src = src, links.back().dst = dst;
    links.back().muSeen.assign(paths.size(), std::numeric_limits<double>::quiet_NaN());
    return linkOf[key] = links.size() - 1;
  }

  // ---- network events: a node's radio off (it is moved out of every range), moves, routes

  std::vector<char> down;     // per node
  std::vector<Vector> where;  // per node: its position (while down it is placed out of reach)
  double txRange = 0.0;
  std::vector<std::pair<int64_t, std::pair<int, std::vector<uint32_t>>>> pathChanges;  // (t [ns], (flow, path))

  void Place(uint32_t node) {
    Vector v = where[node];
    if (down[node]) v.x += 1e9;
    nodes.Get(node)->GetObject<MobilityModel>()->SetPosition(v);
  }

  void SetDown(uint32_t node, bool off) {
    down[node] = off;
    Place(node);
    if (!off) return;
    std::vector<uint64_t> uids;  // what it had queued is dropped, and leaves its MAC
    for (auto& q : queued[node]) uids.push_back(q.first);
    for (uint64_t uid : uids) Leave(uid, node, 4);
    DynamicCast<WifiNetDevice>(devices.Get(node))->GetMac()->GetTxop()->GetWifiMacQueue()->Flush();
  }

  void Move(uint32_t node, double x, double y) {
    where[node] = Vector(x, y, 0.0);
    Place(node);
  }

  bool Dead(uint32_t a, uint32_t b) {  // the link a → b is gone: an end is down or out of range
    return down[a] || down[b] || CalculateDistance(where[a], where[b]) > txRange;
  }

  // the network events' times: integer ns, as every time the glue is handed
  void At(int64_t t, uint32_t node, int kind, double x, double y) {  // kind 0 down, 1 up, 2 move
    Time delay = FromNow(t);
    if (kind == 2) Simulator::Schedule(delay, &Net::Move, this, node, x, y);
    else Simulator::Schedule(delay, &Net::SetDown, this, node, kind == 0);
  }

  void PathAt(int64_t t, int flow, const std::vector<uint32_t>& path) { pathChanges.push_back({t, {flow, path}}); }

  // a loss burst from t to `until` on `ids` (empty: every link), of model `kind` with `params`
  void BurstAt(int64_t t, int64_t until, const std::vector<int>& ids, int kind, const std::vector<double>& params) {
    Simulator::Schedule(FromNow(t), &Net::Burst, this, ids, kind, params);
    Simulator::Schedule(FromNow(until), &Net::Burst, this, ids, 0, params);
  }

  void Burst(std::vector<int> ids, int kind, std::vector<double> params) {
    if (ids.empty()) {
      burstAll = kind, burstAllParams = params;
      for (auto& l : links) l.burstChain = -1;
    }
    for (int id : ids) links[id].burst = kind, links[id].burstParams = params, links[id].burstChain = -1;
  }

  // the data rate from t (an 802.11b mode name) on every node's constant-rate manager
  void RateAt(int64_t t, const std::string& mode) {
    Simulator::Schedule(FromNow(t), &Net::SetRate, this, mode);
  }

  void SetRate(std::string mode) {
    for (uint32_t i = 0; i < devices.GetN(); ++i)
      DynamicCast<WifiNetDevice>(devices.Get(i))->GetRemoteStationManager()->SetAttribute("DataMode", StringValue(mode));
  }

  void RerouteAt(int64_t t) { Simulator::Schedule(FromNow(t), &Net::Reroute, this, t); }

  // routing catches up: the flows' paths as of `t` (empty: no route), and the static host
  // routes of every node rewritten along them
  void Reroute(int64_t t) {
    for (auto& c : pathChanges) {
      if (c.first != t) continue;
      std::vector<uint32_t>& path = paths[c.second.first];
      path = c.second.second.size() >= 2 ? c.second.second : std::vector<uint32_t>{path.front()};
      for (size_t h = 0; h + 1 < path.size(); ++h) Link(path[h], path[h + 1]);
    }
    Ipv4StaticRoutingHelper helper;
    for (uint32_t n = 0; n < nodes.GetN(); ++n) {
      Ptr<Ipv4StaticRouting> routing = helper.GetStaticRouting(nodes.Get(n)->GetObject<Ipv4>());
      for (int r = int(routing->GetNRoutes()) - 1; r >= 0; --r)
        if (routing->GetRoute(r).IsHost()) routing->RemoveRoute(r);
    }
    std::set<std::pair<uint32_t, uint32_t>> set;
    for (const auto& path : paths)
      for (size_t h = 0; h + 2 < path.size(); ++h)
        if (set.insert({path[h], path.back()}).second) Route(path[h], path.back(), path[h + 1]);
    // (a packet queued towards a next hop that is gone is tried until the retry limit, and
    // then counted link down: ns-3's MAC queue keeps it, where the Python network drops it now)
  }

  int AddFlow(const std::vector<uint32_t>& path) {
    int flow = tx.size();
    uint32_t src = path.front(), dst = path.back();
    for (size_t h = 0; h + 1 < path.size(); ++h) Link(path[h], path[h + 1]);
    paths.push_back(path);
    for (auto& l : links) l.muSeen.resize(paths.size(), std::numeric_limits<double>::quiet_NaN());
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

  void SetPrice(int link, double price) { links[link].price = price; }

  void Send(int flow, int seq, uint32_t bytes, double mu) {
    Ptr<Packet> p = Create<Packet>(bytes);
    int64_t now = NowNs();
    uint64_t uid = p->GetUid();
    uint32_t src = paths[flow][0];
    if (paths[flow].size() < 2) {  // no route (network events): dropped at the source
      inflight[uid] = InFlight{Fate{flow, seq, now, now, -1, 0.0, 0.0}, mu, 0, paths[flow]};
      Settle(uid, 2);
      return;
    }
    inflight[uid] = InFlight{Fate{flow, seq, now, now, -1, 0.0, 0.0}, mu, 0, paths[flow]};
    Offer(uid, src);
    if (down[src]) return Leave(uid, src, 4);  // its radio is off
    if (tx[flow]->Send(p) < 0) Leave(uid, src, 0);  // refused at the socket: the queue below is full
  }

  void SendPeriodic(int flow, int64_t start, int64_t period, int64_t until, uint32_t bytes, int seq0) {
    int k = 0;
    for (int64_t t = start; t < until; t = start + (++k) * period)
      Simulator::Schedule(FromNow(t), &Net::Send, this, flow, seq0 + k, bytes, 0.0);
  }

  // false, and nothing sent, if t is before now: the caller raises (no send is moved in time)
  bool SendAt(int64_t t, int flow, int seq, uint32_t bytes, double mu) {
    if (t < NowNs()) return false;
    Simulator::Schedule(FromNow(t), &Net::Send, this, flow, seq, bytes, mu);
    return true;
  }

  // the packet reaches the interface queue of `node` (its source, or a relay that received
  // it): the link towards the next node on its path counts it and reads μ_f in its header
  void Offer(uint64_t uid, uint32_t node) {
    InFlight& f = inflight[uid];
    int link = Link(node, f.path[f.hop + 1]);
    LinkCounters& l = links[link];
    l.sent++;
    l.muSeen[f.fate.flow] = f.mu;
    queued[node][uid] = Queued{link, Simulator::Now().GetSeconds()};
  }

  // the packet leaves `node`'s queue: served (acknowledged, or given up after retries: the
  // MAC service time from the head of its FIFO to now counts) or not (refused, no route);
  // `reason` ≥ 0 settles its fate as dropped there
  void Leave(uint64_t uid, uint32_t node, int reason, bool served = false) {
    auto it = queued[node].find(uid);
    if (it == queued[node].end()) return;
    LinkCounters& l = links[it->second.link];
    double now = Simulator::Now().GetSeconds();
    if (served) {
      l.serviceTime += now - std::max(it->second.offered, freeSince[node]);
      freeSince[node] = now;
    }
    if (reason >= 0) {
      auto f = inflight.find(uid);
      // a frame the next node received (its ACK lost) is not dropped: it goes on from there
      if (f != inflight.end() && f->second.path[f->second.hop] == node) {
        l.dropped[reason]++;
        Settle(uid, reason);
      }
    }
    queued[node].erase(it);
  }

  void Settle(uint64_t uid, int reason) {
    auto it = inflight.find(uid);
    if (it == inflight.end()) return;
    Fate f = it->second.fate;
    f.at = NowNs();
    f.reason = reason;
    fates.push_back(f);
    inflight.erase(it);
    if (haltOnFate) Simulator::Stop();
  }

  void Received(Ptr<Socket> socket) {
    Ptr<Packet> p;
    while ((p = socket->Recv())) Settle(p->GetUid(), -1);
  }

  // `node`'s MAC passes a frame up: the hop to it is done — the link counts the delivery and
  // its delay, and stamps its price into the header as the frame goes through
  void HopReceived(uint32_t node, Ptr<const Packet> p) {
    auto it = inflight.find(p->GetUid());
    if (it == inflight.end()) return;
    InFlight& f = it->second;
    if (f.hop + 1 >= f.path.size()) return;
    uint32_t from = f.path[f.hop];
    if (f.path[f.hop + 1] != node) {
      // its holder forwarded it on a route set since it left (network events): it follows the
      // flow's route from here if that passes this node, else it is on its own way to the end
      if (queued[from].find(p->GetUid()) == queued[from].end()) return;  // (not addressed to this node)
      const std::vector<uint32_t>& now = paths[f.fate.flow];
      auto at = std::find(now.begin(), now.end(), node);
      std::vector<uint32_t> rest = at != now.end() ? std::vector<uint32_t>(at, now.end()) : std::vector<uint32_t>{node, f.path.back()};
      f.path.resize(f.hop + 1);
      f.path.insert(f.path.end(), rest.begin(), rest.end());
    }
    const std::vector<uint32_t>& path = f.path;
    auto q = queued[from].find(p->GetUid());
    LinkCounters& l = links[Link(from, node)];
    l.delivered++;
    if (q != queued[from].end()) l.delaySum += Simulator::Now().GetSeconds() - q->second.offered;
    f.fate.price += l.price;
    if (f.hop == 0) f.fate.first = l.price;
    f.hop++;
    if (node != path.back()) Offer(p->GetUid(), node);
  }

  void HopAcked(uint32_t node, Ptr<const WifiMpdu> mpdu) { Leave(mpdu->GetPacket()->GetUid(), node, -1, true); }

  void MacDropped(uint32_t node, WifiMacDropReason reason, Ptr<const WifiMpdu> mpdu) {
    uint64_t uid = mpdu->GetPacket()->GetUid();
    if (reason == WIFI_MAC_DROP_FAILED_ENQUEUE) return Leave(uid, node, 0);
    auto q = queued[node].find(uid);
    if (q == queued[node].end()) return;
    bool channel = q->second.attempts && q->second.lostAttempt == q->second.attempts;
    // (a next hop that went down or away: link down, as routing will find)
    Leave(uid, node, Dead(node, links[q->second.link].dst) ? 4 : channel ? 3 : 1, true);
  }

  void TxBegin(uint32_t node, Ptr<const Packet> p, double) {  // a DATA attempt of a packet queued at `node`
    auto q = queued[node].find(p->GetUid());
    if (q == queued[node].end()) return;
    q->second.attempts++;
    links[q->second.link].attempts++;
  }

  // `node` decoded a frame of packet `uid`: if it is the DATA of the hop to `node`, the hop's
  // loss model decides whether the channel lost it (drawn once per such frame, as
  // network.links.LossModel.lost is per attempt that would otherwise succeed)
  bool Lost(uint32_t node, uint64_t uid) {
    auto f = inflight.find(uid);
    if (f == inflight.end()) return false;
    const std::vector<uint32_t>& path = f->second.path;
    uint32_t hop = f->second.hop;
    if (hop + 1 >= path.size() || path[hop + 1] != node) return false;
    LinkCounters& l = links[linkOf[std::make_pair(path[hop], node)]];
    // the link's own model, or a burst on it or on every link (network events)
    int kind = l.burst ? l.burst : burstAll ? burstAll : lossKind;
    if (kind == 0) return false;
    const std::vector<double>& v = l.burst ? l.burstParams : burstAll ? burstAllParams : lossParams;  // p, p_gb, p_bg, loss_good, loss_bad
    int& chain = l.burst || burstAll ? l.burstChain : l.chain;
    bool lost;
    if (kind == 1) {
      lost = uniform->GetValue() < v[0];
    } else {
      double s = v[1] + v[2];
      if (chain < 0) chain = uniform->GetValue() < (s > 0 ? v[1] / s : 0.0);
      chain = chain ? uniform->GetValue() >= v[2] : uniform->GetValue() < v[1];
      lost = uniform->GetValue() < (chain ? v[4] : v[3]);
    }
    if (lost) {
      auto q = queued[path[hop]].find(uid);
      if (q != queued[path[hop]].end()) q->second.lostAttempt = q->second.attempts;
    }
    return lost;
  }

  void QueueDropped(uint32_t node, Ptr<const WifiMpdu> mpdu) { Leave(mpdu->GetPacket()->GetUid(), node, 0); }
  void TcDropped(uint32_t node, Ptr<const Packet> p) { Leave(p->GetUid(), node, 0); }

  void IpDropped(uint32_t node, const Ipv4Header&, Ptr<const Packet> p, Ipv4L3Protocol::DropReason reason, Ptr<Ipv4>, uint32_t) {
    Leave(p->GetUid(), node, reason == Ipv4L3Protocol::DROP_NO_ROUTE ? 2 : 0);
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

  void RunUntil(int64_t t) {
    Simulator::Stop(FromNow(t));
    Simulator::Run();
  }

  // every event before `limit` [ns] (at it too if `inclusive`), stopping after the first one
  // that settles a packet's fate; true if it stopped there (the caller hands the packet on and
  // asks again). Integer time: before `limit` is at or before limit − 1. The stop event sits
  // at that last time, so the clock never passes it, and runs after the events already
  // scheduled there; one that those schedule at the same time is run by the next round.
  bool RunAhead(int64_t limit, bool inclusive) {
    int64_t last = inclusive ? limit : limit - 1;
    size_t before = fates.size();
    haltOnFate = true;
    while (fates.size() == before && NextEventNs() <= last) {
      EventId e = Simulator::Stop(FromNow(last));
      Simulator::Run();
      Simulator::Remove(e);  // (not Cancel: a cancelled event stays queued, and NextEventNs would see it)
    }
    haltOnFate = false;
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


class Ns3Link:
    """A hop src → dst of the ns-3 network: what its interface queue measures, read from the
    C++ counters when asked (the fields of :class:`network.links.Link` the cross-layer
    algorithm reads), and the price ``price`` it stamps into the headers of the frames it
    carries (written through to ns-3)."""

    def __init__(self, net, index: int, src: str, dst: str, flows: list["Ns3Flow"]) -> None:
        self._net, self.index, self.src, self.dst = net, index, src, dst
        self._flows = flows
        self.nu = 0.0  # its congestion price ν_l (what a max-weight MAC would weigh; DCF does not)
        self.up = True  # both ends up and within range (network events; kept by the federate)

    @property
    def name(self) -> str:
        return f"{self.src}->{self.dst}"

    @property
    def stats(self) -> "_HopStats":
        c = self._net.links[self.index]
        return _HopStats(int(c.sent), int(c.delivered), float(c.delaySum),
                         {r: int(c.dropped[i]) for i, r in enumerate((QUEUE_FULL, RETRY_LIMIT, NO_ROUTE, CHANNEL_LOSS, LINK_DOWN))
                          if c.dropped[i]},
                         int(c.attempts))

    @property
    def service_time(self) -> float:
        """Σ MAC service time (head of the node's FIFO → ACK, or → given up) of the packets
        that left service."""
        return float(self._net.links[self.index].serviceTime)

    @property
    def mu_seen(self) -> dict[int, float]:
        """The newest delay price μ_f read in a header, per flow that crossed the link."""
        mu = self._net.links[self.index].muSeen
        return {f.index: float(mu[f.index]) for f in self._flows if f.index < mu.size() and not math.isnan(mu[f.index])}

    @property
    def price(self) -> float:
        return float(self._net.links[self.index].price)

    @price.setter
    def price(self, value: float) -> None:
        self._net.SetPrice(self.index, float(value))

    def __repr__(self) -> str:
        return f"Ns3Link({self.name})"


@dataclass
class _HopStats:
    sent: int
    delivered: int
    delay_sum: float
    dropped: dict[str, int]
    attempts: int  # DATA frames sent


@dataclass(eq=False)
class Ns3Flow:
    name: str
    index: int
    path: list[str]
    route: list[Ns3Link]
    unreachable: list[list[float]] = field(default_factory=list)  # [from, to] with no route (network events)


class Ns3Network:
    """The network on ns-3; ``positions`` name → (x, y) in metres, rates in bit/s, times in
    integer nanoseconds — ns-3's Time is an integer count of them, so what the co-simulation
    hands over (a grant, a send) is exactly ns-3's time, and no stop or send is nudged."""

    def __init__(self, positions: dict[str, tuple[float, float]], tx_range: float, data_rate: float, basic_rate: float,
                 queue_limit: int, cw_min: int, cw_max: int, short_retry_limit: int, long_retry_limit: int,
                 rts_threshold: int | None, seed: int, cs_range: float | None = None,
                 loss: tuple[str, dict[str, float]] | None = None) -> None:
        """``loss``: ("bernoulli", {"p"}) or ("gilbert_elliott", {"p_gb", "p_bg", "loss_good",
        "loss_bad"}) per DATA attempt and link, as :mod:`network.links`' models; None: none."""
        glue = load()
        import cppyy

        for rate in (data_rate, basic_rate):
            if rate not in _RATES:
                raise ValueError(f"{rate:g} bit/s is not an 802.11b rate: ns-3 has {', '.join(f'{r:g}' for r in _RATES)}")
        self.names = list(positions)
        self.index = {n: i for i, n in enumerate(self.names)}
        vec = cppyy.gbl.std.vector["double"]
        self._path_vec = cppyy.gbl.std.vector["uint32_t"]
        self.net = glue.Net()
        # RtsCtsThreshold: frames above it use RTS/CTS; None: never (the largest 802.11 MPDU is below 4692)
        model, values = 0, [0.0, 0.0, 0.0, 0.0, 1.0]
        if loss is not None:
            kind, v = loss
            model = {"bernoulli": 1, "gilbert_elliott": 2}[kind]
            values = [v.get("p", 0.0), v.get("p_gb", 0.0), v.get("p_bg", 0.0), v.get("loss_good", 0.0), v.get("loss_bad", 1.0)]
        self.net.Build(vec([float(positions[n][0]) for n in self.names]), vec([float(positions[n][1]) for n in self.names]),
                       float(tx_range), float(cs_range or tx_range), _RATES[data_rate], _RATES[basic_rate], queue_limit,
                       cw_min, cw_max, short_retry_limit, long_retry_limit, 4692 if rts_threshold is None else rts_threshold,
                       seed, model, vec([float(x) for x in values]))
        self.flows: list[Ns3Flow] = []
        self.links: dict[tuple[str, str], Ns3Link] = {}
        self.link_list: list[Ns3Link] = []
        self._routes: set[tuple[int, int]] = set()

    def add_flow(self, name: str, path: list[str]) -> Ns3Flow:
        """A flow along ``path`` (node names, source first): static host routes at every relay."""
        idx = [self.index[n] for n in path]
        dst = idx[-1]
        for here, nxt in zip(idx[:-1], idx[1:]):
            if nxt != dst and (here, dst) not in self._routes:
                self.net.Route(here, dst, nxt)
                self._routes.add((here, dst))
        index = int(self.net.AddFlow(self._path_vec(idx)))
        flow = Ns3Flow(name, index, list(path), [self.link(a, b) for a, b in zip(path[:-1], path[1:])])
        self.flows.append(flow)
        return flow

    def at(self, t: int, kind: str, node: str, position: tuple[float, float] | None = None) -> None:
        """At ``t``: ``down`` (the node's radio off: it is placed out of every range, what it
        had queued is dropped ``link down``), ``up``, or ``move`` to ``position``."""
        x, y = position or (0.0, 0.0)
        self.net.At(_ns(t), self.index[node], {"down": 0, "up": 1, "move": 2}[kind], float(x), float(y))

    def reroute_at(self, t: int, paths: dict[Ns3Flow, list[str]]) -> None:
        """At ``t`` the flows take these paths ([]: no route) and every node's static routes follow."""
        for flow, path in paths.items():
            self.net.PathAt(_ns(t), flow.index, self._path_vec([self.index[n] for n in path]))
        self.net.RerouteAt(_ns(t))

    def burst_at(self, t: int, until: int, links: list[tuple[str, str]] | None, loss: tuple[str, dict]) -> None:
        """A loss burst from ``t`` to ``until`` on ``links`` (None: every link): ``loss`` as in
        the constructor, instead of the links' own model."""
        kind, v = loss
        ids = [] if links is None else [self.link(a, b).index for a, b in links]
        values = [v.get("p", 0.0), v.get("p_gb", 0.0), v.get("p_bg", 0.0), v.get("loss_good", 0.0), v.get("loss_bad", 1.0)]
        import cppyy

        self.net.BurstAt(_ns(t), _ns(until), cppyy.gbl.std.vector["int"](ids),
                         {"none": 0, "bernoulli": 1, "gilbert_elliott": 2}[kind], cppyy.gbl.std.vector["double"](values))

    def rate_at(self, t: int, rate: float) -> None:
        """The data rate [bit/s, an 802.11b rate] from ``t`` on."""
        self.net.RateAt(_ns(t), _RATES[rate])

    def link(self, a: str, b: str) -> Ns3Link:
        if (a, b) not in self.links:
            link = Ns3Link(self.net, int(self.net.Link(self.index[a], self.index[b])), a, b, self.flows)
            self.links[(a, b)] = link
            self.link_list.append(link)
        return self.links[(a, b)]

    def send_periodic(self, flow: Ns3Flow, start: int, period: int, until: int, size: int, seq0: int = 0) -> None:
        """Packets of ``size`` bytes (the MAC payload) at start + k·period < until."""
        self.net.SendPeriodic(flow.index, _ns(start), _ns(period), _ns(until), self._datagram(size), seq0)

    def send_at(self, t: int, flow: Ns3Flow, seq: int, size: int, mu: float = 0.0) -> None:
        """A packet at ``t`` whose header carries the source's delay price ``mu``; one stamped
        before ns-3's now is a CausalityError (it is not moved to now)."""
        if not self.net.SendAt(_ns(t), flow.index, seq, self._datagram(size), float(mu)):
            raise CausalityError(f"ns-3: a packet of flow {flow.name!r} sent at t = {t} ns, before ns-3's now {self.now} ns")

    @staticmethod
    def _datagram(size: int) -> int:
        if size <= HEADERS:
            raise ValueError(f"a {size}-byte packet cannot hold the {HEADERS} bytes of LLC, IP and UDP headers ns-3 adds")
        return size - HEADERS

    def run(self, until: int) -> None:
        """Every event before ``until``; the clock ends at it."""
        self.net.RunUntil(_ns(until))

    def run_ahead(self, limit: int, inclusive: bool) -> bool:
        """Events before ``limit`` (and at it if ``inclusive``), halting after the first that
        settles a packet: True then (new entries in :meth:`fates`). The clock stays at or
        before the last time it may run (no nudge past ``limit``)."""
        return bool(self.net.RunAhead(_ns(limit), bool(inclusive)))

    def next_event_time(self) -> int | None:
        """When ns-3's next event is [ns], None if nothing is scheduled."""
        t = int(load().NextEventNs())
        return None if t == _NEVER else t

    @property
    def now(self) -> int:
        """ns-3's clock [ns]."""
        return int(load().NowNs())

    def fates(self) -> list[tuple[int, int, int, int, str | None, float, float]]:
        """(flow, seq, sent [ns], at [ns], drop reason or None, header price, its first hop's
        part) of every packet whose fate is known."""
        return [(f.flow, f.seq, int(f.sent), int(f.at), _REASONS[f.reason], f.price, f.first) for f in self.net.fates]

    def take_fates(self) -> list[tuple[int, int, int, int, str | None, float, float]]:
        """:meth:`fates` since the last call, forgotten here (bounded memory over a long run)."""
        out = self.fates()
        self.net.fates.clear()
        return out

    @property
    def in_network(self) -> int:
        return int(self.net.inflight.size())

    def airtime(self, until: float) -> float:
        """The share of [0, ``until`` s] some frame was on the air."""
        return float(self.net.Airtime(until)) / until if until > 0 else math.nan

    def close(self) -> None:
        load().Destroy()

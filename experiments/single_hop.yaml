# yaml-language-server: $schema=../schema/experiment.json
# Single-hop scenario of the paper (Sec. VI-B1): three robot joints, each controlled by a
# passive PI controller on its own node; six nodes all within range of each other, on the
# packet-level network (2 Mbit/s, 260-byte packets, 250 m ranges).
# The paper's full scheme: adaptive sampling from the double prices, delay requirements
# tuned online by Table I from the W^l lower bound, max-weight scheduling on the prices.
# `--set network.mac=dcf` runs it over IEEE 802.11 DCF instead; the sampling.policy
# `fixed` with a period and a delay_requirement number gives the paper's baselines.
name: single_hop
duration: 180          # s (paper: 180 s)
seed: 1
reference:
  kind: sine
  period: 20.0         # s: what the Sec. VI gains follow (docs/results.md); --set reference.period=1 for 1 Hz
  amplitude: 1.0
network:
  kind: packet
  mac: maxweight       # scheduling on the congestion prices (eq. 31); dcf works too
  maxweight: {weights: price}
  capacity: 2.0e6      # bit/s data rate (paper: 2 Mbit/s)
  packet_size: 260     # bytes of payload (paper)
  tx_range: 250        # m (paper)
  cs_range: 250        # m, interference / carrier-sense range (paper)
  queue_limit: 50      # packets per link interface queue (ns-2 default)
  topology:
    nodes:             # [x, y] in metres: a 3 x 2 block 50 m apart, all in range
      n1: [0, 0]
      n2: [50, 0]
      n3: [100, 0]
      n4: [0, 50]
      n5: [50, 50]
      n6: [100, 50]
trace:
  level: signals
adaptation:
  update_period: 0.2   # s between price updates
  beta: 0.3            # congestion-price step: at most a factor e^±beta per update
  gamma: 0.05          # delay-price step, slower than beta
  outer_period: 2.0    # s between Table I steps
  adjustment: 0.002    # s, Table I's initial step a_h
  epsilon: 0.0005      # s, Table I's tolerance
loops:
  - name: loop1        # no disturbance on plant 1 (paper)
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop2
    plant:
      fmu: robot_joint
      node: n2
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n5}
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop3
    plant:
      fmu: robot_joint
      node: n3
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n6}
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)

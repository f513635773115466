# yaml-language-server: $schema=../schema/experiment.json
# Single-hop scenario of the paper (Sec. VI-B1): three robot joints, each controlled by a
# passive PI controller on its own node; six nodes in range of each other.
# On the `fixed` network (constant delay, no contention): the comparison case for the
# packet-level 802.11 network of single_hop.yaml.
name: single_hop_fixed
duration: 180          # s (paper: 180 s)
seed: 1
reference:
  kind: sine
  period: 20.0         # s: what the Sec. VI gains follow (docs/results.md); --set reference.period=1 for 1 Hz
  amplitude: 1.0
network:
  kind: fixed
  delay: 0.005         # s, every packet
  loss: 0.0
  capacity: 2.0e6      # bit/s (paper: 2 Mbit/s)
  packet_size: 260     # bytes of payload (paper)
trace:
  level: signals
loops:
  - name: loop1        # no disturbance on plant 1 (paper)
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n2}
    sampling:   {policy: fixed, period: 0.0125}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop2
    plant:
      fmu: robot_joint
      node: n3
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: fixed, period: 0.0125}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop3
    plant:
      fmu: robot_joint
      node: n5
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n6}
    sampling:   {policy: fixed, period: 0.0125}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)

# broken on purpose (type_capacity_with_unit): derived from experiments/single_hop_fixed.yaml
name: single_hop_fixed
duration: 180          # s (paper: 180 s)
seed: 1
reference:
  kind: sine
  period: 1.0          # s: 80 samples at the paper's optimal T = 0.0125 s
  amplitude: 1.0
network:
  kind: fixed
  delay: 0.005         # s, every packet
  loss: 0.0
  capacity: 2 Mbit/s      # bit/s (paper: 2 Mbit/s)
  packet_size: 260     # bytes of payload (paper)
trace:
  level: signals
loops:
  - name: loop1        # no disturbance on plant 1 (paper)
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n2}
    sampling:   {policy: fixed, period: 0.0125}
  - name: loop2
    plant:
      fmu: robot_joint
      node: n3
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: fixed, period: 0.0125}
  - name: loop3
    plant:
      fmu: robot_joint
      node: n5
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n6}
    sampling:   {policy: fixed, period: 0.0125}

# broken on purpose (type_event_two_changes): derived from experiments/multi_hop_grid.yaml
name: multi_hop_grid
duration: 180
seed: 1
reference: {kind: sine, period: 1.0, amplitude: 1.0}
network:
  kind: packet
  mac: maxweight       # scheduling on the congestion prices (eq. 31)
  maxweight: {weights: price}
  capacity: 2.0e6
  packet_size: 260
  tx_range: 250
  cs_range: 250
  queue_limit: 50
  events: [{at: 60, down: n6, up: n7}]
  topology:
    grid: {rows: 3, cols: 4, spacing: 200}
trace:
  level: signals
adaptation:
  update_period: 0.2   # s between price updates
  beta: 0.02           # congestion-price step (dimensionless, scaled per link)
  gamma: 0.005         # delay-price step (dimensionless, scaled per flow), slower than beta
  outer_period: 2.0    # s between Table I steps
  adjustment: 0.002    # s, Table I's initial step a_h
  epsilon: 0.0005      # s, Table I's tolerance
loops:
  - name: loop1
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}
  - name: loop2
    plant:
      fmu: robot_joint
      node: n5
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n8}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}
  - name: loop3
    plant:
      fmu: robot_joint
      node: n9
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n12}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}

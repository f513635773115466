# broken on purpose (unknown_key_generate): derived from experiments/large/grid_50_loops.yaml
name: grid_50_loops
duration: 60
seed: 1
reference: {kind: sine, period: 1.0, amplitude: 1.0}
network:
  kind: packet
  mac: dcf
  capacity: 2.0e6
  packet_size: 260
  tx_range: 250
  cs_range: 250
  queue_limit: 50
  topology:
    grid: {rows: 10, cols: 10, spacing: 200}
trace:
  level: signals
generate:
  count: 50
  hops: 2              # plant and controller two hops apart on the link graph
  seed: 7              # which pairs
  plant: {fmu: robot_joint}
  controller: {fmu: pi_controller}
  sampling: {policy: fixed, period: 0.1}
  disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
  disturbed_every: 2
  stager: 0.3

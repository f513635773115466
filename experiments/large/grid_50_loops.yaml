# yaml-language-server: $schema=../../schema/experiment.json
# 50 loops on a 10 x 10 grid, 200 m apart (with 250 m ranges only horizontal and vertical
# neighbours hear each other): every node hosts one endpoint, each plant two hops from its
# controller, so every flow is relayed once; 802.11 DCF, fixed sampling at 0.1 s. Every
# other plant gets the paper's 1 s noise bursts every 15 s, staggered by 0.3 s per loop.
name: grid_50_loops
duration: 60
seed: 1
reference: {kind: sine, period: 20.0, amplitude: 1.0}   # s (docs/results.md)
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
  wave: {fill: energy_hold}     # passive; holds through late samples (docs/results.md)
  disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
  disturbed_every: 2
  stagger: 0.3

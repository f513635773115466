# yaml-language-server: $schema=../../schema/experiment.json
# 100 loops on a random geometric network: 250 nodes uniform in a 2.5 km square with 250 m
# ranges (mean degree about 7); each plant 1 to 3 hops from its controller, at most one
# endpoint per node; 802.11 DCF, fixed sampling at 0.2 s. Every third plant gets the
# paper's noise bursts, staggered by 0.5 s per loop.
name: random_100_loops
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
    random: {n: 250, area: 2500, seed: 3}
trace:
  level: signals
generate:
  count: 100
  hops: [1, 3]
  seed: 11
  plant: {fmu: robot_joint}
  controller: {fmu: pi_controller}
  sampling: {policy: fixed, period: 0.2}
  wave: {fill: energy_hold}     # passive; holds through late samples (docs/results.md)
  disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
  disturbed_every: 3
  stagger: 0.5

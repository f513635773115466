# yaml-language-server: $schema=../../schema/sweep.json
# The fixed-delay single-hop experiment over sampling periods and network delays, three
# seeds each: `cosim sweep experiments/sweeps/single_hop_fixed_periods.yaml --workers 2`.
name: single_hop_fixed_periods
base: ../single_hop_fixed.yaml          # relative to this file
set:                                    # every variant
  duration: 30
  trace.level: "off"
grid:                                   # cartesian product
  loops.*.sampling.period: [0.005, 0.0125, 0.025]
variants:                               # crossed with the grid
  - {network.delay: 0.002}
  - {network.delay: 0.01}
seeds: [1, 2, 3]
plot: {x: loops.*.sampling.period, y: tracking_error}

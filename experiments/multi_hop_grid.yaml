# yaml-language-server: $schema=../schema/experiment.json
# Multi-hop scenario of the paper (Sec. VI-B2): 12 nodes in a 3 x 4 grid, 200 m apart, so
# that with 250 m ranges only horizontal and vertical neighbours hear each other (the
# diagonal is 283 m). Plants and controllers sit at the edges; each pair talks across the
# grid over shortest-path routes (3 hops), loop2 through the middle row, where its flows
# contend with both other loops' flows. With the paper's 250 m interference range the rows
# are hidden terminals for each other's second hops: `cosim network` shows the knee between
# T = 0.045 s (3 % loss) and 0.035 s (15 %) under DCF at fixed sampling times.
# The paper's full scheme runs by default: adaptive sampling from the double prices,
# Table I delay requirements, max-weight scheduling on the prices; `--set network.mac=dcf`
# runs the same adaptation over 802.11 DCF. The loops start at T = 0.05 s.
#
#   n1  n2  n3  n4      loop1: plant n1  <-> controller n4
#   n5  n6  n7  n8      loop2: plant n5  <-> controller n8   (the middle)
#   n9  n10 n11 n12     loop3: plant n9  <-> controller n12
name: multi_hop_grid
duration: 180
seed: 1
reference: {kind: sine, period: 20.0, amplitude: 1.0}   # s (docs/results.md)
network:
  kind: packet
  mac: maxweight       # scheduling on the congestion prices (eq. 31)
  maxweight: {weights: price}
  capacity: 2.0e6
  packet_size: 260
  tx_range: 250
  cs_range: 250
  queue_limit: 50
  topology:
    grid: {rows: 3, cols: 4, spacing: 200}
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
  - name: loop1
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop2
    plant:
      fmu: robot_joint
      node: n5
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n8}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop3
    plant:
      fmu: robot_joint
      node: n9
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n12}
    sampling:   {policy: adaptive, period: 0.05, delay_requirement: optimal}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)

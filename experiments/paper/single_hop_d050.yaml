# yaml-language-server: $schema=../../schema/experiment.json
# Paper reproduction (Sec. VI). Single hop, fixed delay requirement D = 0.05 s: Table II row
# 2, Fig. 8a. Reference sin(2πt/20 s), not the paper's 80 samples per period (1 s at T =
# 12.5 ms): the Sec. VI loop's bandwidth is 0.53 Hz, so at 1 Hz even the continuous loop
# errs by 0.75 on average, 100× the paper's 0.0069; at 20 s its floor is 0.0058 and the
# error measures what the paper compares (noise rejection, delay, loss); `--set
# reference.period=1` gives 1 s. Otherwise the paper's settings: three robot joints with
# passive PI controllers (Sec. VI), white noise PSD 1 on loops 2 and 3 in 1 s bursts every
# 15 s (none on loop 1), 2 Mbit/s, 260-byte packets, 250 m transmission and interference
# ranges, 180 s. The MAC is IEEE 802.11 DCF, as in the paper's ns-2 runs (its single-hop
# optimum T = 12.5 ms at 50 % load is DCF's saturation knee); `--set network.mac=maxweight`
# schedules on the prices. All six: experiments/paper/run_all.sh, then `cosim report
# runs/paper/*` (docs/results.md).
name: single_hop_d050
duration: 180          # s (paper: 180 s)
seed: 1
reference: {kind: sine, period: 20.0, amplitude: 1.0}   # s: see the note above
network:
  kind: packet
  mac: dcf             # IEEE 802.11 DCF, as the paper's ns-2 runs (docs/results.md)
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
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: 0.05}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop2
    plant:
      fmu: robot_joint
      node: n2
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n5}
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: 0.05}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop3
    plant:
      fmu: robot_joint
      node: n3
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n6}
    sampling:   {policy: adaptive, period: 0.0125, delay_requirement: 0.05}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)

# yaml-language-server: $schema=../../schema/experiment.json
# Paper reproduction (Sec. VI). The 12-node grid at Table IV's fixed sampling times 0.0117,
# 0.0176, 0.0117 s. Reference sin(2πt/20 s), not the paper's 80 samples per period (1 s at T
# = 12.5 ms): the Sec. VI loop's bandwidth is 0.53 Hz, so at 1 Hz even the continuous loop
# errs by 0.75 on average, 100× the paper's 0.0069; at 20 s its floor is 0.0058 and the
# error measures what the paper compares (noise rejection, delay, loss); `--set
# reference.period=1` gives 1 s. Otherwise the paper's settings: three robot joints with
# passive PI controllers (Sec. VI), white noise PSD 1 on loops 2 and 3 in 1 s bursts every
# 15 s (none on loop 1), 2 Mbit/s, 260-byte packets, 250 m transmission and interference
# ranges, 180 s. The MAC is IEEE 802.11 DCF, as in the paper's ns-2 runs (its single-hop
# optimum T = 12.5 ms at 50 % load is DCF's saturation knee); `--set network.mac=maxweight`
# schedules on the prices. All six: experiments/paper/run_all.sh, then `cosim report
# runs/paper/*` (docs/results.md).
name: grid_fixed
duration: 180
seed: 1
reference: {kind: sine, period: 20.0, amplitude: 1.0}   # s: see the note above
network:
  kind: packet
  mac: dcf             # IEEE 802.11 DCF, as the paper's ns-2 runs (docs/results.md)
  capacity: 2.0e6
  packet_size: 260
  tx_range: 250
  cs_range: 250
  queue_limit: 50
  topology:
    grid: {rows: 3, cols: 4, spacing: 200}
trace:
  level: signals
loops:
  - name: loop1
    plant:      {fmu: robot_joint, node: n1}
    controller: {fmu: pi_controller, node: n4}
    sampling:   {policy: fixed, period: 0.0117}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop2
    plant:
      fmu: robot_joint
      node: n5
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n8}
    sampling:   {policy: fixed, period: 0.0176}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)
  - name: loop3
    plant:
      fmu: robot_joint
      node: n9
      disturbance: {psd: 1.0, bursts: {every: 15, duration: 1, start: 15}}
    controller: {fmu: pi_controller, node: n12}
    sampling:   {policy: fixed, period: 0.0117}
    wave:       {fill: energy_hold}   # passive; holds through late samples (docs/results.md)

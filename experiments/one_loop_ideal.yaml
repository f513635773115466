# yaml-language-server: $schema=../schema/experiment.json
# One robot joint and its PI controller over an ideal network (no delay, no loss): what is
# left of the tracking error is the discretization's. Shrink the sampling period to watch
# it approach the continuous-time loop.
name: one_loop_ideal
duration: 60
seed: 0
reference: {kind: sine, period: 20.0, amplitude: 1.0}   # s (docs/results.md)
network: {kind: ideal}
loops:
  - name: joint
    plant:      {fmu: robot_joint}
    controller: {fmu: pi_controller}
    sampling:   {policy: fixed, period: 0.0125}

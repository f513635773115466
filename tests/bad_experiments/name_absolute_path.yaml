# broken on purpose (name_absolute_path): derived from experiments/one_loop_ideal.yaml
name: /tmp/cosim_owned
duration: 20
seed: 0
reference: {kind: sine, period: 1.0, amplitude: 1.0}
network: {kind: ideal}
loops:
  - name: joint
    plant:      {fmu: robot_joint}
    controller: {fmu: pi_controller}
    sampling:   {policy: fixed, period: 0.0125}

# broken on purpose (syntax_alias_bomb): derived from experiments/one_loop_ideal.yaml
name: one_loop_ideal
duration: 20
seed: 0
l0: &l0 [lol]
l1: &l1 [*l0, *l0, *l0, *l0, *l0, *l0, *l0, *l0, *l0, *l0]
l2: &l2 [*l1, *l1, *l1, *l1, *l1, *l1, *l1, *l1, *l1, *l1]
l3: &l3 [*l2, *l2, *l2, *l2, *l2, *l2, *l2, *l2, *l2, *l2]
l4: &l4 [*l3, *l3, *l3, *l3, *l3, *l3, *l3, *l3, *l3, *l3]
l5: &l5 [*l4, *l4, *l4, *l4, *l4, *l4, *l4, *l4, *l4, *l4]
l6: &l6 [*l5, *l5, *l5, *l5, *l5, *l5, *l5, *l5, *l5, *l5]
l7: &l7 [*l6, *l6, *l6, *l6, *l6, *l6, *l6, *l6, *l6, *l6]
l8: &l8 [*l7, *l7, *l7, *l7, *l7, *l7, *l7, *l7, *l7, *l7]
lol: *l8
reference: {kind: sine, period: 1.0, amplitude: 1.0}
network: {kind: ideal}
loops:
  - name: joint
    plant:      {fmu: robot_joint}
    controller: {fmu: pi_controller}
    sampling:   {policy: fixed, period: 0.0125}

# Experiment 1 of the paper on the robot (robosuite's Baxter), at the scale one 2-core
# machine allows: graph G1, 300 epochs of K=8 trials of T=70 steps, 5 seeds, the three
# systems with the floor and the ceiling. `--backend kinematic` runs the same protocol on
# the twin, for the side-by-side table in the README.
name: exp1_robot
seeds: 5
backend: robosuite
world:
  schedule:
    - {from_epoch: 0, graph: G1}
protocol:
  epochs: 300
  trials_per_epoch: 8
  trial_steps: 70
  eval_every: 10
  checkpoint_every: 10
systems:  # in the order the runs start: the cheap ceiling first, the costly floor last
  oracle: {}
  hgrail: {}
  mgrail: {}
  bandit_mdb: {}
  random: {}

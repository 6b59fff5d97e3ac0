# Experiment 1 (configs/exp1.yaml: graph G1, 500 epochs, 20 seeds) with the count-based
# novelty selector beside H-GRAIL and Bandit-MDB, the reference systems on the same skills.
# The import path works whether or not the package is installed (it must be importable);
# installed, `novelty: {}` names the same class by the entry point this package registers.
name: exp1-novelty
seeds: 20
world:
  schedule:
    - {from_epoch: 0, graph: G1}
protocol:
  epochs: 500
  trials_per_epoch: 8
  trial_steps: 70
  eval_every: 10
systems:
  novelty: {type: "hgrail_novelty.agent:CountNovelty"}
  hgrail: {}
  bandit_mdb: {}

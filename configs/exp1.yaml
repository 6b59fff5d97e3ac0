# Experiment 1 of the paper: where to handle interdependencies (M-GRAIL vs Bandit-MDB),
# with H-GRAIL alongside. Graph G1 (a chain of four ending in cyan, a chain of two),
# 500 epochs of K=8 trials of T=70 steps, 20 seeds. System defaults live in their Params.
name: exp1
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
  mgrail: {}
  bandit_mdb: {}
  hgrail: {}

# Experiment 2 of the paper: non-stationary interdependencies. G1 for 1000 epochs, then the
# chains reversed (G2) for 1000 more; 20 seeds. H-GRAIL stores curricula; M-GRAIL is shown
# on demand both ways: running the asked goal's skill alone (mgrail, the paper's reading)
# and chaining greedily on its own learnt Q-values (mgrail_chain, trained identically), so
# that whether its values hold a usable curriculum is measured.
name: exp2
seeds: 20
world:
  schedule:
    - {from_epoch: 0, graph: G1}
    - {from_epoch: 1000, graph: G2}
protocol:
  epochs: 2000
  trials_per_epoch: 8
  trial_steps: 70
  eval_every: 10
systems:
  hgrail: {}
  mgrail: {}
  mgrail_chain: {}

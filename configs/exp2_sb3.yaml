# Experiment 2 (configs/exp2.yaml: G1 for 1000 epochs, then G2 for 1000 more; 20 seeds)
# with SB3 skills: H-GRAIL and M-GRAIL (alone and chaining on its Q-values) over one
# goal-conditioned SAC+HER, the all-SB3 hierarchy, and flat SAC+HER at the skills' speed
# settings. See docs/sb3.md.
name: exp2_sb3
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
  hgrail_sac: {}
  mgrail_sac: {}
  mgrail_chain_sac: {}
  hier_sb3: {}
  flat_sac: {her: true, batch_size: 128, train_freq: 4}

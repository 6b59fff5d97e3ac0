# Experiment 1 (configs/exp1.yaml: G1, 500 epochs of K=8 trials of T=70 steps, 20 seeds)
# with SB3 skills: the GRAIL systems' selectors over one goal-conditioned SAC+HER
# (context-free for H-GRAIL and M-GRAIL, contextual for Bandit-MDB), the all-SB3 hierarchy
# (a DQN over options), flat SAC+HER at the skills' speed settings (one gradient step
# of 128 every 4 world steps), and flat PPO at SB3's defaults. See docs/sb3.md.
name: exp1_sb3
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
  hgrail_sac: {}
  mgrail_sac: {}
  bandit_mdb_sac: {}
  hier_sb3: {}
  flat_sac: {her: true, batch_size: 128, train_freq: 4}
  flat_ppo: {}

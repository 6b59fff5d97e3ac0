# Experiment 1 (configs/exp1.yaml: G1, 500 epochs of K=8 trials of T=70 steps, 20 seeds)
# with TorchRL skills: H-GRAIL's selectors over one goal-conditioned SAC+HER policy trained
# with TorchRL, the seeds of each worker trained as one batch (agents/torchrl_sac.py;
# hgrail_sac's skill settings). See docs/torchrl.md.
name: exp1_torchrl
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
  hgrail_torchrl: {}

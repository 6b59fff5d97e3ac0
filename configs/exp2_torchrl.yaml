# Experiment 2 (configs/exp2.yaml: G1 for 1000 epochs, then G2 for 1000 more; 20 seeds)
# with TorchRL skills: H-GRAIL's selectors over one goal-conditioned SAC+HER policy trained
# with TorchRL, the seeds of each worker trained as one batch (agents/torchrl_sac.py;
# hgrail_sac's skill settings). See docs/torchrl.md.
name: exp2_torchrl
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
  hgrail_torchrl: {}

# Checking the SB3 baselines' one departure from SB3's defaults (docs/sb3.md): the fixed
# entropy coefficient 0.001 of the SAC skills and of flat_sac, against SB3's `auto`. Same data,
# seeds and budget per setting as configs/tuning/grail.yaml (docs/tuning.md): development-split
# graphs, tuning seeds (base seed 1000) that no reported run uses, the paper's protocol.
purpose: "Tuning: SAC's entropy coefficient (0.001 against SB3's auto) on development graphs and tuning seeds"
defaults:
  seed: 1000
  seeds: 2
  protocol: {epochs: 500, trials_per_epoch: 8, trial_steps: 70, eval_every: 10}
  systems:
    hgrail_sac: {}
    hgrail_sac-ent_coef_auto: {type: hgrail_sac, skills: {ent_coef: auto}}
    flat_sac: {her: true, batch_size: 128, train_freq: 4}  # the setting of configs/exp1_sb3.yaml
    flat_sac-ent_coef_auto: {type: flat_sac, her: true, batch_size: 128, train_freq: 4, ent_coef: auto}
random_graphs: {split: development, depths: [2, 3, 4], per_depth: 1}

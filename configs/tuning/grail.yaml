# Tuning the GRAIL family's defaults (docs/tuning.md): the same budget of six settings per
# system, one factor at a time around the defaults, on development-split graphs and on
# tuning seeds (base seed 1000) that no reported run uses (they use base seed 0).
purpose: "Tuning: six settings per GRAIL system on development graphs and tuning seeds"
defaults:
  seed: 1000
  seeds: 2
  protocol: {epochs: 500, trials_per_epoch: 8, trial_steps: 70, eval_every: 10}
  systems:
    hgrail: {}
    hgrail-hidden128: {type: hgrail, skills: {hidden: 128}}
    hgrail-skill_lr0.001: {type: hgrail, skills: {lr: 0.001}}
    hgrail-temperature0.02: {type: hgrail, goal_selector: {temperature: 0.02}}
    hgrail-temperature0.1: {type: hgrail, goal_selector: {temperature: 0.1}}
    hgrail-subgoal_alpha0.1: {type: hgrail, subgoal_selector: {alpha: 0.1}}
    mgrail: {}
    mgrail-hidden128: {type: mgrail, skills: {hidden: 128}}
    mgrail-skill_lr0.001: {type: mgrail, skills: {lr: 0.001}}
    mgrail-temperature0.05: {type: mgrail, goal_selector: {temperature: 0.05}}
    mgrail-temperature0.2: {type: mgrail, goal_selector: {temperature: 0.2}}
    mgrail-initial0: {type: mgrail, goal_selector: {initial: 0.0}}
    bandit_mdb: {}
    bandit_mdb-hidden128: {type: bandit_mdb, skills: {hidden: 128}}
    bandit_mdb-skill_lr0.001: {type: bandit_mdb, skills: {lr: 0.001}}
    bandit_mdb-temperature0.02: {type: bandit_mdb, goal_selector: {temperature: 0.02}}
    bandit_mdb-temperature0.1: {type: bandit_mdb, goal_selector: {temperature: 0.1}}
    bandit_mdb-bandit_lr0.3: {type: bandit_mdb, goal_selector: {lr: 0.3}}
random_graphs: {split: development, depths: [2, 3, 4], per_depth: 1}

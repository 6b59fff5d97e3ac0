# One graph family (depth 3, fan-in up to 3, no change) in generated worlds of 6, 8, 10 and 12
# buttons, test split: how each system's competence and cost grow with the number of buttons.
purpose: "Scale: the same graph family (depth 3, fan-in 3) at 6, 8, 10 and 12 buttons; held out, for reporting only"
defaults:
  seeds: 3
  protocol: {epochs: 300, trials_per_epoch: 8, trial_steps: 70, eval_every: 25}
  systems: {hgrail: {}, mgrail: {}, bandit_mdb: {}, random: {}, oracle: {}, hgrail_scripted: {}}
generated_worlds: {split: test, sizes: [6, 8, 10, 12], depths: [3], per_family: 2, fan_in: 3, changes: 0}

# Generated worlds of 8 to 12 buttons (envs/layout.py), graphs of depth 2 to 8 with fan-in up
# to 3 (envs/families.py), one decoy a world (a button that lights, its preconditions drawn as
# any button's, but that is nobody's precondition in any graph of the schedule), three changes
# over the run (a new graph, two buttons swapped, a new graph), 12 trials an epoch (K = the
# largest world's buttons: the oracle, lighting one button a trial, can light any goal's every
# ancestor in one epoch; with the paper's K = 8 a goal of depth 7 or 8 was out of its reach),
# development split. Tune systems and choose defaults here, never on hard-test.
purpose: "Hard worlds, development split: 8-12 buttons, depth 2-8, fan-in 3, a decoy, three changes; for tuning"
defaults:
  seeds: 3
  protocol: {epochs: 300, trials_per_epoch: 12, trial_steps: 70, eval_every: 25}
  systems: {hgrail: {}, mgrail: {}, bandit_mdb: {}, random: {}, oracle: {}, hgrail_scripted: {}}
generated_worlds:
  {split: development, sizes: [8, 10, 12], depths: [2, 4, 6, 8], per_family: 2, fan_in: 3, changes: 3,
   decoys: 1}

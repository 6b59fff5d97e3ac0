# One stationary graph per task, each a shape of dependency the paper's G1 mixes or lacks.
purpose: "Graph structure: chains of depth 1, 3 and 5, fan-in, fan-out and independent buttons"
defaults:
  seeds: 10
  protocol: {epochs: 500, trials_per_epoch: 8, trial_steps: 70, eval_every: 10}
  systems: {hgrail: {}, mgrail: {}, bandit_mdb: {}, random: {}, oracle: {}}
tasks:
  independent:  # no dependencies: what intrinsic motivation alone does
    world: {schedule: [{from_epoch: 0, graph: independent}]}
  chain_1:      # one precondition: green <- red
    world: {schedule: [{from_epoch: 0, graph: {green: [red]}}]}
  chain_3:      # the long chain of G1 alone: cyan needs three goals before it
    world: {schedule: [{from_epoch: 0, graph: {green: [red], blue: [green], cyan: [blue]}}]}
  chain_5:      # every button in one chain: magenta needs all five others in order
    world:
      schedule:
        - from_epoch: 0
          graph: {green: [red], blue: [green], cyan: [blue], yellow: [cyan], magenta: [yellow]}
  fan_in:       # one goal with three preconditions, in any order
    world: {schedule: [{from_epoch: 0, graph: {cyan: [red, green, blue]}}]}
  fan_out:      # one precondition shared by three goals
    world: {schedule: [{from_epoch: 0, graph: {green: [red], blue: [red], cyan: [red]}}]}

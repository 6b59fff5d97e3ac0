# One stationary graph per task, each a shape of dependency the paper's G1 mixes or lacks,
# and one world with more buttons than the paper's six.
purpose: "Graph structure: chains of depth 1, 3 and 5, fan-in, fan-out, independent buttons, eight buttons"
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
  eight_buttons:  # G1 plus orange and purple in a third row: purple needs orange and magenta
    world:
      buttons:
        red: [0.00, -0.05, 0.83]
        green: [0.00, -0.20, 0.83]
        blue: [0.00, -0.35, 0.83]
        cyan: [0.15, -0.35, 0.83]
        yellow: [0.15, -0.20, 0.83]
        magenta: [0.15, -0.05, 0.83]
        orange: [0.00, 0.08, 0.83]
        purple: [0.15, 0.08, 0.83]
      schedule:
        - from_epoch: 0
          graph:
            {green: [red], blue: [green], cyan: [blue], magenta: [yellow], purple: [orange, magenta]}

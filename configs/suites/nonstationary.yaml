# Schedules beyond the paper's single reversal: recovering again and again, changes that
# only add or only remove one dependency (a stored curriculum must grow or shrink, not flip),
# and buttons that move while the graph stays (the curriculum holds, the skills must re-aim).
purpose: "Non-stationarity: three changes, a change adding a dependency, a change removing one, buttons that move"
defaults:
  seeds: 10
  protocol: {epochs: 2000, trials_per_epoch: 8, trial_steps: 70, eval_every: 10}
  systems: {hgrail: {}, mgrail: {}, bandit_mdb: {}, random: {}, oracle: {}}
tasks:
  three_changes:      # G1, G2, G1, G2 every 500 epochs
    world:
      schedule:
        - {from_epoch: 0, graph: G1}
        - {from_epoch: 500, graph: G2}
        - {from_epoch: 1000, graph: G1}
        - {from_epoch: 1500, graph: G2}
  add_dependency:     # at 1000 yellow comes to need cyan: magenta's chain grows from 1 to 5
    world:
      schedule:
        - {from_epoch: 0, graph: G1}
        - from_epoch: 1000
          graph: {green: [red], blue: [green], cyan: [blue], yellow: [cyan], magenta: [yellow]}
  remove_dependency:  # at 1000 blue no longer needs green: cyan's chain shrinks from 3 to 1
    world:
      schedule:
        - {from_epoch: 0, graph: G1}
        - from_epoch: 1000
          graph: {green: [red], blue: [], cyan: [blue], magenta: [yellow]}
  swap_buttons:       # at 1000 red and cyan (the chain's ends) swap places, G1 unchanged
    world:
      schedule:
        - {from_epoch: 0, graph: G1}
        - from_epoch: 1000
          buttons: {red: [0.15, -0.35, 0.83], cyan: [0.00, -0.05, 0.83]}

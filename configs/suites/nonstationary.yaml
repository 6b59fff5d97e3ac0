# Schedules beyond the paper's single reversal: recovering again and again, and changes that
# only add or only remove one dependency (a stored curriculum must grow or shrink, not flip).
purpose: "Non-stationarity: three changes, a change adding a dependency, a change removing one"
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

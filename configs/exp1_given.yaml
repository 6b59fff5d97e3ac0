# Experiment 1 (configs/exp1.yaml: graph G1, 500 epochs of K=8 trials of T=70 steps, 20
# seeds) in the given-skills track: scripted skills, so that only goal discovery and practice
# allocation are learnt. Preconditions inferred from successes, H-GRAIL's and M-GRAIL's
# selectors, uniform goals. See agents/scripted_skills.py and docs/metrics.md ("Tracks").
name: exp1_given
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
  infer_scripted: {}
  hgrail_scripted: {}
  mgrail_scripted: {}
  random_scripted: {}

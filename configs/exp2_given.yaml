# Experiment 2 (configs/exp2.yaml: G1 for 1000 epochs, then the chains reversed, G2, for 1000
# more; 20 seeds) in the given-skills track: scripted skills, so that only goal discovery and
# practice allocation are learnt, and an inferred graph must be unlearnt after the change
# (infer_scripted's beliefs lock after it; infer_explore_scripted unlearns them).
# See agents/scripted_skills.py and docs/metrics.md ("Tracks").
name: exp2_given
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
  infer_scripted: {}
  infer_explore_scripted: {}
  hgrail_scripted: {}
  mgrail_scripted: {}
  random_scripted: {}

# Two seeds of the floor and the ceiling on the paper's graph G1: under a minute.
seeds: 2
protocol:
  epochs: 40
  eval_every: 10
systems:
  random: {}
  oracle: {}

name: exp2_sb3
seed: 0
seeds: 20
backend: kinematic
world:
  buttons:
    red:
    - 0.0
    - -0.05
    - 0.83
    green:
    - 0.0
    - -0.2
    - 0.83
    blue:
    - 0.0
    - -0.35
    - 0.83
    cyan:
    - 0.15
    - -0.35
    - 0.83
    yellow:
    - 0.15
    - -0.2
    - 0.83
    magenta:
    - 0.15
    - -0.05
    - 0.83
  home:
  - 0.02
  - -0.22
  - 0.98
  workspace_low:
  - -0.15
  - -0.5
  - 0.83
  workspace_high:
  - 0.3
  - 0.1
  - 1.15
  step_size: 0.05
  press_radius: 0.03
  schedule:
  - from_epoch: 0
    graph: G1
  - from_epoch: 1000
    graph: G2
protocol:
  epochs: 2000
  trials_per_epoch: 8
  trial_steps: 70
  eval_every: 10
  skill_context: ancestors
  checkpoint_every: 50
metrics:
  threshold: 0.9
  final_fraction: 0.1
  bootstrap: 10000
systems:
  hgrail_sac:
    type: hgrail_sac
    code:
      distribution: hgrail-bench
      version: 0.1.0
      commit: 05d5348e5e4cb43489e46871ebd070a5e401745e-dirty
    competence:
      beta: 0.1
      window: 10
      motivation: absolute
    goal_selector:
      rule: softmax
      temperature: 0.05
      epsilon: 0.1
      lr: 0.1
    subgoal_selector:
      rule: epsilon_greedy
      temperature: 0.05
      epsilon: 0.1
      alpha: 0.3
      gamma: 0.9
      initial: 0.0
    trial_cost: 0.0
    skills:
      learning_rate: 0.0003
      gamma: 0.99
      net_arch:
      - 64
      - 64
      length_scale: 0.1
      device: cpu
      buffer_size: 100000
      learning_starts: 1000
      batch_size: 128
      train_freq: 4
      gradient_steps: 1
      tau: 0.005
      ent_coef: 0.001
      her: true
      kind: sac
      wait_for_reward: true
  hier_sb3:
    type: hier_sb3
    code:
      distribution: hgrail-bench
      version: 0.1.0
      commit: 05d5348e5e4cb43489e46871ebd070a5e401745e-dirty
    high_level:
      learning_rate: 0.001
      gamma: 0.99
      net_arch:
      - 64
      - 64
      buffer_size: 10000
      learning_starts: 100
      batch_size: 32
      gradient_steps: 1
      target_update_interval: 100
      exploration_steps: 1000
      exploration_initial_eps: 1.0
      exploration_final_eps: 0.05
    skills:
      learning_rate: 0.0003
      gamma: 0.99
      net_arch:
      - 64
      - 64
      length_scale: 0.1
      device: cpu
      buffer_size: 100000
      learning_starts: 1000
      batch_size: 128
      train_freq: 4
      gradient_steps: 1
      tau: 0.005
      ent_coef: 0.001
      her: true
      kind: sac
      wait_for_reward: true

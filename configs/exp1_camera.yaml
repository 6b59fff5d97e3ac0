# Experiment 1 (configs/exp1.yaml: G1, 500 epochs of K=8 trials of T=70 steps, 20 seeds) on
# the kinematic twin perceiving through the model of the robot's ceiling camera
# (world.perception: camera_model, fitted to the robot's camera: envs/camera_model.py,
# docs/robot.md#the-twins-camera-model): caps hidden by the arm, errors of the camera's size,
# a miss reported as its last detected position. The learnt-skills systems of exp1 with the
# oracle and random as the bounds.
name: exp1_camera
seeds: 20
world:
  schedule:
    - {from_epoch: 0, graph: G1}
  perception: camera_model
  camera: {missing: last}
protocol:
  epochs: 500
  trials_per_epoch: 8
  trial_steps: 70
  eval_every: 10
systems:
  hgrail: {}
  mgrail: {}
  bandit_mdb: {}
  random: {}
  oracle: {}

"""A goal-conditioned reaching policy for the button world, trained with TorchRL's PPO on the
native batched env (``train.py``) and benchmarked as a system (``policy.ReachPolicy``)."""

# CPU preset: scan mode (each frame's egocentric range-scan patch + odometry; SLAMuZero's mapper registers
# them into its own 64x64 map), 32x8x8 hidden, 2 blocks in g.
# Inference costs (benchmarks/model.py, benchmarks/slam.py) set how many simulations it affords on a laptop.
model:
  kind: slamuzero
  num_actions: 64            # goal grid G = 8
  observation:
    mode: scan
    map_size: 64
    frames: 13               # of up to 25 per interval: every other one (docs/model.md)
  hidden_channels: 32
  hidden_size: 8
  encoder_channels: 32
  repr_blocks: 1
  dynamics_blocks: 2
  head_channels: 16
  fc_hidden: 64
  value_support: {max_value: 1.0, bins: 31}
  reward_support: {max_value: 1.0, bins: 31}
learner:
  batch_size: 64
  unroll_steps: 5
  td_steps: 10
  discount: 0.99
  optimizer: adam
  lr: 0.0003
  warmup_steps: 100
  grad_clip_norm: 5.0
  weights: {value: 0.25, reward: 1.0, policy: 1.0, map: 1.0, pose_position: 1.0, pose_heading: 1.0,
            map_latent: 0.5, pose_correction: 0.1, l2: 0.0001}

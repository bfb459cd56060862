# Tiny preset for tests: scan mode, 32x32 map, 16x8x8 hidden, 4x4 goal grid. Seconds per hundred steps on a CPU.
# (Tests of the classical-map debugging mode override model.observation.mode=map.)
model:
  kind: slamuzero
  num_actions: 16            # goal grid G = 4
  observation:
    mode: scan
    map_size: 32
    frames: 13
  hidden_channels: 16
  hidden_size: 8
  encoder_channels: 16
  repr_blocks: 1
  dynamics_blocks: 1
  head_channels: 8
  fc_hidden: 32
  value_support: {max_value: 1.0, bins: 21}
  reward_support: {max_value: 1.0, bins: 21}
learner:
  batch_size: 16
  unroll_steps: 3
  td_steps: 5
  discount: 0.99
  lr: 0.003
  grad_clip_norm: 5.0
  weights: {l2: 0.0}

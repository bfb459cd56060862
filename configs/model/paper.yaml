# Paper preset (SLAMuZero, ICAPS 2024, Table 1): RGB 256x256 frames, 64x16x16 hidden state, 8 residual
# blocks in g, n = 10, K = 5. The search side of Table 1 (30 simulations) lives in the search config.
# The same model: and learner: sections are in the train config configs/paper.yaml: change both together
# (tests/test_project.py fails when they differ).
# h learns the projection of each RGB frame onto a 32 x 32 egocentric patch of 0.1 m cells (Active Neural
# SLAM's vision range, 3.2 m), trained against the range sensor's patch of the same frame.
model:
  kind: slamuzero
  num_actions: 64            # goal grid G = 8
  observation:
    mode: rgb
    frames: 4
    rgb_size: 256
    map_size: 64
    patch_rows: 32
    patch_cols: 32
    patch_resolution_m: 0.1
  mapper: {ego_channels: 8, pose_channels: 32, supersample: 4}
  hidden_channels: 64
  hidden_size: 16
  encoder_channels: 64
  repr_blocks: 2
  dynamics_blocks: 8
  head_channels: 32
  fc_hidden: 128
  value_support: {max_value: 1.0, bins: 51}
  reward_support: {max_value: 1.0, bins: 51}
learner:
  batch_size: 64
  unroll_steps: 5
  td_steps: 10
  discount: 0.99
  optimizer: adam
  lr: 0.0003
  warmup_steps: 1000
  lr_schedule: cosine
  total_steps: 200000
  min_lr_ratio: 0.05
  grad_clip_norm: 5.0
  weights: {value: 0.25, reward: 1.0, policy: 1.0, map: 1.0, pose_position: 1.0, pose_heading: 1.0,
            map_latent: 0.5, pose_correction: 0.1, ego: 1.0, l2: 0.0001}

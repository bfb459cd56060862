# The paper's sizes (SLAMuZero, ICAPS 2024, Table 1): RGB 256x256 frames from a camera at 1.25 m, vision
# range 64 cells, 64x16x16 hidden state, 8 residual blocks in g, 30 simulations, n = 10, K = 5.
# h sees the RGB frames and their odometry poses, never a map: its mapper learns to project each frame onto a
# 32 x 32 egocentric patch (3.2 m at 0.1 m, trained against the range sensor's patch of the same frame),
# corrects the odometry and registers the patches (docs/model.md). LoCoBot-like noise on.
# Meant for a GPU learner and a cluster:  slamuzero train --config configs/paper.yaml --address HEAD:6379
# Its model: and learner: sections are also the preset configs/model/paper.yaml (load_preset("paper")):
# change both together; tests/test_project.py fails when they differ.
# Replay memory: a segment holds 16 steps of 4 x 3 x 256 x 256 frames, ~13.2 MB raw; 4,500 segments are
# 59 GB, within half of a 128 GB machine's RAM (`slamuzero train` states it and refuses what cannot fit; the
# paper's 1M frames are ~55,000 decisions, ~3,400 segments, so the replay holds the whole run).
world:
  map: {size: 480, resolution: 0.05}
  sensor: {range_m: 3.2}       # 64 cells
  camera: {rgb: true, width: 256, height: 256, camera_height_m: 1.25}
  scan_patch: {enabled: true, rows: 32, cols: 32, resolution_m: 0.1}   # the projection's training target
  local_map: {enabled: false}
  noise: {actuation: true, odometry: true}
  max_steps: 1000
goal:
  grid: 8
  union_own_obstacles: true    # the classical walls join the network's map, moved by the pose correction,
  union_memory: 3              # only those first seen in the last 3 decisions (older ones carry older drift)
model:
  kind: slamuzero
  num_actions: 64
  observation: {mode: rgb, frames: 4, rgb_size: 256, map_size: 64, patch_rows: 32, patch_cols: 32,
                patch_resolution_m: 0.1}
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
search:
  policy: muzero
  num_simulations: 30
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
replay:
  num_shards: 4
  capacity: 4500               # x ~13.2 MB = 59 GB (see the top); 100,000 would need 1.3 TB
  min_size_to_sample: 64
  samples_per_insert: 16       # Table 1: 16 samples per trajectory
  error_buffer: 16384
  insert_timeout_s: 0          # workers wait for the learner as long as it takes (no error)
  compression: lz4
actors:
  num_workers: 16
  envs_per_worker: 4           # Table 1: 4 trajectories
  plans: procedural:train
  planning_map: slam           # plan on the network's own map
  weight_update_every: 16
  segment_length: 16
  num_cpus: 1
run:
  name: paper
  max_frames: 1000000          # the paper's 1M frames
  report_every_s: 30
  learner: {publish_every: 20, checkpoint_every: 2000, prefetch: 4, device: auto, num_cpus: 2, num_gpus: 1}

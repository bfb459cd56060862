# Laptop default: SLAMuZero in map mode (configs/model/cpu.yaml sizes, but a 32x32 network map and batch 32,
# which makes a learner step ~6x cheaper on a CPU; the robot's position as an input plane; value weight 1.0)
# on procedural houses, a local Ray cluster with 2 rollout workers x 4 envs, 2 replay shards in memory and
# one CPU (or CUDA) learner.
#   slamuzero train --config configs/local.yaml [run.max_minutes=30] [actors.num_workers=4]
world:
  map: {size: 480}             # 24 m x 24 m at 0.05 m
  max_steps: 1000              # T
goal:
  grid: 8                      # 64 goal cells
model:
  kind: slamuzero
  num_actions: 64
  observation: {mode: map, map_size: 32}   # 0.75 m cells over the 24 m map
  pose_position_plane: true    # the robot's cell as an input plane (run 5 of docs/training.md)
  hidden_channels: 32
  hidden_size: 8
  encoder_channels: 32
  repr_blocks: 1
  dynamics_blocks: 2
  head_channels: 16
  fc_hidden: 64
  value_support: {max_value: 1.0, bins: 31}
  reward_support: {max_value: 1.0, bins: 31}
search:
  policy: muzero
  num_simulations: 16
  dirichlet_fraction: 0.25
  dirichlet_alpha: 0.3
  temperature_schedule: [[0, 1.0], [1000, 0.5], [2000, 0.25]]   # by learner step
learner:
  batch_size: 32
  unroll_steps: 5
  td_steps: 10
  discount: 0.99
  optimizer: adam
  lr: 0.001
  warmup_steps: 50
  grad_clip_norm: 5.0
  # value 1.0, not MuZero's 0.25: with 0.25 more search made the agent worse (docs/training.md, runs 2-5)
  weights: {value: 1.0, reward: 1.0, policy: 1.0, map: 1.0, pose_position: 1.0, pose_heading: 1.0, l2: 0.0001}
replay:
  num_shards: 2
  capacity: 4000               # segments of 16 decisions
  min_size_to_sample: 8
  samples_per_insert: 64       # windows per segment (4 per core step): 2 learner steps per segment
  error_buffer: 4096
  insert_timeout_s: 0          # workers wait for the learner as long as it takes (no error)
actors:
  num_workers: 2
  envs_per_worker: 4
  plans: procedural:train
  decisions_per_call: 4
  weight_update_every: 8
  segment_length: 16
  push_batch: 2
  num_cpus: 0.5
run:
  name: local
  max_minutes: 30
  report_every_s: 10
  learner_steps_per_call: 5
  learner: {publish_every: 10, checkpoint_every: 200, prefetch: 2, device: auto, num_cpus: 1}

# Laptop default: SLAMuZero that maps itself. Each low-level frame's egocentric range-scan patch and its odometry
# pose go into h; its mapper predicts a patch per frame, corrects the odometry from consecutive views and
# registers the patches into its own 32x32 map (docs/model.md). No map input, LoCoBot-like actuation and odometry
# noise on, and the planner plans on the network's own map at its believed pose (actors.planning_map: slam).
# The mapper assumes walls at right angles (model.mapper.manhattan; results say so in pose_priors).
# configs/model/cpu.yaml sizes with a 32x32 network map and batch 32 (a learner step ~6x cheaper on a CPU), the
# robot's position as an input plane and value weight 1.0; procedural houses, a local Ray cluster with
# 2 rollout workers x 4 envs, 2 replay shards in memory and one CPU (or CUDA) learner.
#   slamuzero train --config configs/local.yaml [run.max_minutes=30] [actors.num_workers=4]
world:
  map: {size: 480}             # 24 m x 24 m at 0.05 m
  max_steps: 1000              # T
  noise: {actuation: true, odometry: true}
  scan_patch: {enabled: true, rows: 18, cols: 24, resolution_m: 0.1875}   # 3.4 m x 4.5 m around the 3.2 m fan
  local_map: {enabled: false}  # the egocentric crop of the classical map: not an input of this network
  wall_compass: true           # each scan's wall direction mod 90 deg, robot frame (shared/world/walls.py)
goal:
  grid: 8                      # 64 goal cells
  # Every goal's gain estimated on the classical map of range readings (odometry frame; model.gain_input below)
  gain_estimate_map: classical
  # The planner plans on the network's map in its belief frame. Its recent classical walls, moved by the pose
  # correction (union_own_obstacles: true, union_memory: 3), lift held-out AUC a lot but cost 0.53x the frames/s
  # (the planner replans on every new wall across its path; docs/training.md, "What the recent own walls cost"):
  # off in training, on wherever the trained agent is evaluated (run.eval_overrides below).
  union_own_obstacles: false
  # The fine planning map's walls are the union of many 0.1875 m patch rasterisations: at 0.5 they come out ~3x
  # as thick as the classical map's, at 0.75 ~2x with 99 % of the classical wall cells kept (tests/slam).
  planner: {obstacle_threshold: 0.75}
model:
  kind: slamuzero
  num_actions: 64
  observation: {mode: scan, map_size: 32, frames: 13, patch_rows: 18, patch_cols: 24, patch_resolution_m: 0.1875}
  # The pose: the least-squares motion prior (commands + bumps fused with the odometry) and the Manhattan fix
  # (the belief's heading held to the walls' right angles, from the wall compass): docs/model.md.
  mapper: {motion_prior: true, manhattan: true}
  pose_position_plane: true    # the robot's cell as an input plane (run 5 of docs/training.md)
  # h reads the own-map gain estimate of every goal as a plane, and the root's prior starts as its softmax
  # (a learned weight, 3.0 at first): with the walls at evaluation, real-plan AUC 0.769 against frontier's 0.701
  # (t 2.64, 22 of 30) at 150 k frames, where this config without them reached 0.753 (t 1.79; docs/reanalyse.md)
  gain_input: true
  gain_prior: 3.0
  hidden_channels: 32
  hidden_size: 8
  encoder_channels: 32
  decoder_channels: 16         # q's map head: 0.65x the learner step, 0.77x a simulation, no worse (docs/training.md)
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
  # The rollout workers search with 4 simulations (evaluation keeps 16): the learned Q does not rank goals yet
  # (value probe rho ~0), 16 searched no better than 1, and 4 cost ~0.3x 16. With samples_per_insert 32 this
  # trains at ~630 frames/s against ~300, no worse at 150 k frames over 3 seeds (docs/training.md).
  simulations_schedule: [[0, 4]]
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
  weights: {value: 1.0, reward: 1.0, policy: 1.0, map: 1.0, pose_position: 1.0, pose_heading: 1.0,
            map_latent: 0.5, pose_correction: 0.1, l2: 0.0001}
replay:
  num_shards: 2
  capacity: 4000               # segments of 16 decisions
  min_size_to_sample: 8
  samples_per_insert: 32       # windows per segment (2 per core step): 1 learner step per segment
  error_buffer: 4096
  insert_timeout_s: 0          # workers wait for the learner as long as it takes (no error)
  compression: lz4             # per-frame patches are mostly unknown cells: lz4 shrinks a segment ~10x
actors:
  num_workers: 2
  envs_per_worker: 4
  plans: procedural:train
  decisions_per_call: 4
  weight_update_every: 8
  segment_length: 16
  push_batch: 2
  num_cpus: 0.5
  planning_map: slam           # plan on the network's own map (the classical map is the baseline's)
run:
  name: local
  max_minutes: 30
  report_every_s: 10
  learner_steps_per_call: 5
  learner: {publish_every: 10, checkpoint_every: 200, prefetch: 2, device: auto, num_cpus: 1}
  # How the trained agent is evaluated (slamuzero eval, the benchmarks, run.eval_every_steps), not trained: with
  # its recent own walls. On the 150 k-frame runs of this config they lift val AUC 0.498 -> 0.602 (t 6.2, 20/0)
  # and real-plan AUC 0.686 -> 0.753 (t 4.6, 28/2) at no training cost (docs/world.md, "Own walls on a believed map").
  eval_overrides: [goal.union_own_obstacles=true, goal.union_memory=3]

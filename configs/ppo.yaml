# The PPO CNN-LSTM explorer (HouseExpo/PseudoSLAM's PPO project, docs/ppo.md) for 30 minutes on a 2-core machine:
# 2 rollout workers x 8 low-level envs, one on-policy replay shard, the learner on 1 CPU. Noise on, as for every
# agent compared with it; T = 1000 low-level steps.
#   slamuzero train --config configs/ppo.yaml [run.max_minutes=30] [actors.num_workers=4]
algorithm: ppo
world:
  map: {size: 480}               # 24 m x 24 m at 0.05 m
  local_map: {size: 128, stack: 4, anchor: centre}   # 6.4 m around the robot; 64 x 64 cells of 0.1 m after ppo.env.pool
  noise: {actuation: true, odometry: true}
  max_steps: 1000                # T: an episode is truncated here
ppo:
  env:                           # shared/world/lowlevel.py LowLevelConfig
    area_weight: 0.9             # alpha_o
    action_weight: 0.1           # alpha_a
    area_unit_m2: 1.0            # r_o in m^2 of newly covered (true) area
    forward_reward: 1.0          # r_a of a forward move
    collision_reward: -1.0
    terminate_coverage: 0.95     # training episodes end at 95 % of the free area (scoring runs the full T)
    pool: 2
  net:                           # shared/networks/ppo_net.py PPONetConfig
    channels: [32, 64, 64]
    kernels: [8, 4, 3]
    strides: [4, 2, 1]
    fc: 512
    lstm: 128
  train:                         # learner/ppo/config.py PPOTrainConfig
    gamma: 0.99
    gae_lambda: 0.95
    reward_scale: 0.1            # returns O(1) for the value head (and value_clip's units)
    clip_ratio: 0.2
    value_clip: 0.2
    value_coef: 0.5
    entropy_coef: 0.01
    epochs: 2                    # 4 in the first run: with the numba world the workers outpace the learner,
                                 # so fresher data beats reuse (docs/ppo.md, Measured: t 1.9 -> 3.6 on val)
    minibatches: 4
    segments_per_batch: 32       # x 32 steps = 1024 frames per update
    take_timeout_s: 5.0
    lr: 0.0003
    lr_schedule: linear
    lr_final_ratio: 0.1
    total_updates: 800           # ~ what 30 minutes give on 2 cores (~2 s per update at E = 2)
    max_grad_norm: 0.5
    target_kl: 0.0
replay:
  mode: on_policy                # each segment is taken once; stale ones are dropped and counted
  max_version_lag: 1             # a segment acted by weights older than learner_version - 1 is never trained on
  num_shards: 1
  capacity: 64                   # queued segments (2 batches): back-pressure keeps the workers near the learner
  insert_timeout_s: 0
actors:
  num_workers: 2
  envs_per_worker: 8
  plans: procedural:train
  segment_length: 32             # core steps per segment; PPO's tail is always 1 step (actors.segment_tail unused)
  decisions_per_call: 32
  weight_update_every: 32        # pull the newest weights every segment
  push_batch: 4
  num_cpus: 0.5
run:
  name: ppo
  max_minutes: 30
  report_every_s: 10
  learner_steps_per_call: 1      # one PPO update (E epochs over a batch) per call
  learner: {publish_every: 1, checkpoint_every: 50, prefetch: 0, device: auto, num_cpus: 1}

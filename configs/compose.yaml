# docker-compose.yml's training run: configs/local.yaml's model and world, with the replay on the
# compose file's Redis (AOF on, password from .env) and placement by custom resources: the learner
# on ray-head (resource learner), rollout workers on ray-worker containers (resource rollout).
#   docker compose up -d --scale ray-worker=2      # then: docker compose logs -f train
# More workers: scale ray-worker and raise actors.num_workers (4 per container) in this file.
world:
  map: {size: 480}             # 24 m x 24 m at 0.05 m
  max_steps: 1000              # T
goal:
  grid: 8                      # 64 goal cells
model:
  kind: slamuzero
  num_actions: 64
  observation: {mode: map, map_size: 64}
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
learner:
  batch_size: 64
  unroll_steps: 5
  td_steps: 10
  discount: 0.99
  optimizer: adam
  lr: 0.001
  warmup_steps: 50
  grad_clip_norm: 5.0
  weights: {value: 0.25, reward: 1.0, policy: 1.0, map: 1.0, pose_position: 1.0, pose_heading: 1.0, l2: 0.0001}
replay:
  backend: redis               # durable: a restarted shard reloads what it acknowledged
  redis_host: redis            # the compose service; only reachable on the compose network
  redis_port: 6380
  redis_password_env: SLAMUZERO_REDIS_PASSWORD   # set on every Ray node from .env
  run_name: compose
  num_shards: 2
  capacity: 4000               # segments of 16 decisions
  min_size_to_sample: 8
  samples_per_insert: 64       # windows per segment (4 per core step)
  error_buffer: 4096
actors:
  num_workers: 2
  envs_per_worker: 4
  plans: procedural:train
  decisions_per_call: 4
  weight_update_every: 8
  segment_length: 16
  push_batch: 2
  num_cpus: 0.5
  resources: {rollout: 1}      # ray-worker containers offer 4 each: scale them to add workers
run:
  name: compose
  max_minutes: 30
  report_every_s: 10
  learner_steps_per_call: 5
  learner: {publish_every: 10, checkpoint_every: 200, prefetch: 2, device: auto, num_cpus: 1,
            resources: {learner: 1}}   # the head container offers one: the learner runs there

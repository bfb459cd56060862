# Smoke run: the tiny model on small houses; trains on a local Ray cluster (2 workers x 2 envs, 2 shards)
# and stops by itself after 30 learner steps with a checkpoint, within a minute on a 2-core machine.
#   slamuzero train --config configs/smoke.yaml
world:
  map: {size: 256}
  max_steps: 150
goal:
  grid: 4
model:
  kind: slamuzero
  num_actions: 16
  observation: {mode: map, map_size: 16}
  hidden_channels: 16
  hidden_size: 4
  encoder_channels: 16
  repr_blocks: 1
  dynamics_blocks: 1
  head_channels: 8
  fc_hidden: 32
  value_support: {max_value: 1.0, bins: 21}
  reward_support: {max_value: 1.0, bins: 21}
search:
  policy: muzero
  num_simulations: 4
learner:
  batch_size: 16
  unroll_steps: 3
  td_steps: 5
  lr: 0.003
replay:
  num_shards: 2
  capacity: 400
  min_size_to_sample: 4
actors:
  num_workers: 2
  envs_per_worker: 2
  plans: procedural:train
  decisions_per_call: 4
  weight_update_every: 4
  segment_length: 8
  push_batch: 2
  num_cpus: 0.5
run:
  name: smoke
  max_learner_steps: 30
  report_every_s: 2.0
  learner_steps_per_call: 5
  learner: {publish_every: 5, checkpoint_every: 10, prefetch: 2, num_cpus: 0.5}
  ray_num_cpus: 4
  dashboard: false

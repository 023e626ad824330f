# Smoke test: a tiny but real league (<= 3 min on 2 cores), used by the test suite.
seed: 0
env:
  timing:
    max_episode_s: 6.0
    history_len: 4
  wait_action: keep          # as configs/default.yaml: the responder's wait / commit head
learner:
  responder_head: hazard
  hidden: [32, 32]
  epochs: 2
  minibatches: 2
league:
  iterations: 3
  snapshot_every: 1
  archive_every: 2
  eval_episodes: 2
  episodes_per_iter: 4
  record_eval: 1
  max_cell_halfwidth: 0.3
  max_cell_episodes: 4
  trace_episodes: 2
  exploit_iterations: 1
  exploit_episodes: 2
workers:
  num_workers: 1
  ray_address: local        # a private Ray instance: tests never join a cluster already on the machine
  envs_per_worker: 2
logging:
  wandb: disabled
  progress_every_s: 0.0

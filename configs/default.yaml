# The embedded default: a real, short league on one machine (minutes on 2 cores).
# `make run` trains the frozen intent estimator into runs/estimator first if it is missing.
seed: 0
env:
  launch:
    mode: scaled
    beta: 0.8
  timing:
    max_episode_s: 4.0
    history_len: 8
  estimator: runs/estimator
learner:
  lr: 0.003
  lr_schedule: linear
  entropy_coef: 0.003
  hidden: [64, 64]
  epochs: 8
  minibatches: 4
league:
  iterations: 20
  snapshot_every: 4
  archive_every: 8
  meta_solver: nash
  episodes_per_iter: 16
  eval_episodes: 8
  record_eval: 1
workers:
  num_workers: 2
  envs_per_worker: 2
  cpus_per_worker: 1.0
logging:
  wandb: offline
  progress_every_s: 5.0

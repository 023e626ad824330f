# Paper run v2 (beta = 0.9): a cluster-sized league. Scale workers to the cluster (see README,
# configs/cluster/). On one 2-core machine it runs, but for many hours.
seed: 2
env:
  launch:
    mode: scaled
    beta: 0.9
  timing:
    max_episode_s: 6.0
    history_len: 8
  estimator: runs/estimator-all   # the default config's (trained on every decision)
  wait_action: keep          # the responder's wait / commit head, as configs/default.yaml
learner:
  estimator_samples: all
  responder_head: hazard
  lr: 0.0003
  lr_schedule: linear
  entropy_coef: 0.01
  hidden: [128, 128]
  epochs: 4
  minibatches: 8
league:
  iterations: 400
  snapshot_every: 20
  archive_every: 100
  meta_solver: nash
  episodes_per_iter: 256
  eval_episodes: 32
  record_eval: 2
workers:
  num_workers: 32
  envs_per_worker: 4
  cpus_per_worker: 1.0
logging:
  wandb: offline
  progress_every_s: 30.0

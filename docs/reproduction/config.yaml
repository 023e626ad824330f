seed: 0
env:
  pitch:
    goal_distance: 7.5
    goal_width: 2.6
    goal_height: 1.0
    post_radius: 0.05
    num_regions: 2
    region_centers:
    - -0.85
    - 0.85
    region_half_width: 0.35
    ball_radius: 0.11
    ball_mass: 0.43
    ball_rolling_friction: 0.003
    ball_sliding_friction: 0.5
    keeper_x_offset: 0.35
    keeper_yaw: 3.141592653589793
    shooter_distance:
    - 1.5
    - 1.8
    shooter_bearing: 0.17
    shooter_heading: 0.1
    shooter_lateral: 0.1
  timing:
    physics_dt: 0.002
    control_hz: 50.0
    decision_hz: 10.0
    max_episode_s: 6.0
    initiator_delay_s: 0.1
    history_len: 8
  launch:
    mode: scaled
    beta: 0.8
    nominal_speed: 10.0
    spin: rolling
  robots:
    source: builtin
    torque_scale: 1.0
    mass_scale: 1.0
    foot_friction_scale: 1.0
  skills:
    shooter: reference
    keeper: reference
    shooter_policy: ''
    keeper_policy: ''
    start_jitter: 0.02
  estimator: runs/estimator
  wait_action: keep
learner:
  lr: 0.001
  lr_schedule: linear
  gamma: 0.99
  gae_lambda: 0.98
  clip: 0.2
  value_clip: 0.2
  entropy_coef: 0.005
  value_coef: 0.5
  max_grad_norm: 0.5
  epochs: 8
  minibatches: 4
  hidden:
  - 64
  - 64
  normalize_obs: true
  normalize_adv: true
  estimator_hidden:
  - 64
  - 64
  estimator_epochs: 30
  estimator_lr: 0.001
  estimator_batch_size: 256
  estimator_val_fraction: 0.2
  estimator_episodes: 200
  estimator_revision_prob: 0.0
  estimator_samples: pre_contact
  value_norm: true
  entropy_coef_end: 0.0
  responder_entropy_scale: 1.0
  explore_logit_std: 0.0
  responder_head: hazard
  critic: history
  placement: actor
  device: cpu
league:
  iterations: 30
  snapshot_every: 5
  meta_solver: nash
  eval_episodes: 8
  archive_every: 10
  replicator_steps: 2000
  replicator_lr: 0.1
  record_eval: 1
  checkpoint_every: 1
  episodes_per_iter: 64
  responder_episodes_per_iter: null
  self_play_episodes: 0
  keep_checkpoints: 3
  scripted_share: 0.3
  scripted_initiators:
  - reactive
  strike_branches: 0
  max_cell_halfwidth: 0.25
  max_cell_episodes: 24
  trace_episodes: 12
  exploit_iterations: 4
  exploit_init: latest
  exploit_episodes: 40
workers:
  num_workers: 2
  envs_per_worker: 2
  cpus_per_worker: 1.0
  ray_address: auto
  max_restarts: 3
  connect_timeout_s: 180.0
logging:
  wandb: offline
  project: penalty-league
  progress_every_s: 10.0
dicmap:
  nominal_episodes: 40
  branch_leads_s:
  - 1.0
  - 0.9
  - 0.8
  - 0.7
  - 0.6
  - 0.5
  - 0.4
  - 0.3
  - 0.2
  - 0.1
  - 0.05
  branches_per_target: 1
  branch_qvel_noise: 0.0
  feint_delays_s: []
  eta: 0.5
  eta_range:
  - 0.3
  - 0.7
  probe_policy: defer
  defer_leads_s:
  - 0.4
  - 0.3
  - 0.2
  - 0.1
  - 0.0
  - -0.1
  - -0.2
  - -0.3
  - -0.4
  - -0.5
  - -0.6
  commit_lead_s: 0.0
  react_delay_s: 0.1
  follow_lead_s: 0.0
  readability_folds: 5
  readability_l2: 1.0
  posterior_draws: 20000
  channel_resolution: 0.05
  num_probe_workers: 2
  probe_backend: process
  jobs_per_batch: 8
  kick: skill
  scripted_contact_s: 1.0
  scripted_commit_lead_s: 0.3
  scripted_aim_z: 0.3

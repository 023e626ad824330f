# The embedded default: a real, short league on one machine (target ≤ 15 min on 2 cores, not met on stop 29's
# and stop 30's machines: 1,861 s and 1,877 s; they ran 2.1× and 2.2× slower per physics step than the one where
# the 32-episode default took 539 s, docs/RESULTS.md "League").
# `make run` trains the frozen intent estimator into runs/estimator-all first if it is missing. It is trained on
# every decision of the nominal episodes, post-contact ones included (learner.estimator_samples: all): the keeper
# reads its ŷ at every decision, and with an estimator that had seen pre-contact histories only some keepers
# lost most of the balls they waited for until contact (docs/RESULTS.md, "League").
# The responder starts neutral in continuous time: its hazard head (learners.model) commits at a rate of one
# per episode time limit at initialisation, whatever the decision rate; action 0 waits (keeps the command in
# force), so one cover decision is a commitment. No hand-set prior, no shaping. A share of the keeper's training
# episodes is played against the scripted reactive shooter (fixed, outside the payoff matrix), which punishes
# early dives while the league's own shooters move (docs/RESULTS.md, "League").
seed: 0
env:
  launch:
    mode: scaled
    beta: 0.8
  timing:
    max_episode_s: 6.0
    history_len: 8
  estimator: runs/estimator-all
  wait_action: keep
learner:
  estimator_samples: all    # what runs/estimator-all was trained on (league.run refuses a mismatch)
  responder_head: hazard
  lr: 0.001                 # 3e-3 collapsed in 2 of 4 seeds; with scripted_share, 1e-3 met the target in 2 of 4
  lr_schedule: linear
  gae_lambda: 0.98          # terminal-only ±5 rewards: credit reaches back to the decisions before contact
  entropy_coef: 0.005
  entropy_coef_end: 0.0
  hidden: [64, 64]
  epochs: 8
  minibatches: 4
  placement: actor          # one learner actor per role (in-process with --local)
league:
  iterations: 30
  episodes_per_iter: 64     # per role and iteration; 32 met the save target at 3 of 6 seeds, 64 at 7 of 8
  snapshot_every: 5
  archive_every: 10
  meta_solver: nash
  scripted_share: 0.3       # of the keeper's training episodes, against scripted_initiators
  scripted_initiators: [reactive]
  eval_episodes: 8
  max_cell_halfwidth: 0.25
  max_cell_episodes: 24
  trace_episodes: 12
  exploit_iterations: 4     # best responses warm-started from the newest members (exploit_init), then trained
  exploit_init: latest      # against the frozen meta-strategy: fresh 8-iteration ones measured 0.000 first and last;
                            # best (the table's best member) was no stronger over the eight e64 seeds (stop 31)
  exploit_episodes: 40
  record_eval: 1
workers:
  num_workers: 2
  envs_per_worker: 2
  cpus_per_worker: 1.0
logging:
  wandb: offline
  progress_every_s: 10.0

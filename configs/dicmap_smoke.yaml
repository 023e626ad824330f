# DIC-Map smoke run (tests, plumbing): PD-hold robots and a scripted kick, tiny counts, one in-process worker.
#   python -m analysis.dicmap --config configs/dicmap_smoke.yaml --out /tmp/dicmap_smoke
# The scripted launch at 1.0 s follows the command in force 0.3 s earlier, so tau_c is about 0.25 s.
# A hold keeper never saves, so this run ends at "timing not certified" (tau_d undefined) unless a
# moving keeper is configured (env.skills.keeper: reference) or injected (tests).
seed: 0
env:
  skills:
    shooter: hold
    keeper: hold
  timing:
    max_episode_s: 2.5
logging:
  progress_every_s: 2.0
dicmap:
  nominal_episodes: 4
  branch_leads_s: [0.5, 0.3, 0.2, 0.1]
  defer_leads_s: [0.3, 0.1, 0.0, -0.2, -0.4, -0.6]
  commit_lead_s: 0.0
  react_delay_s: 0.1
  follow_lead_s: 0.0
  readability_folds: 2
  posterior_draws: 2000
  probe_backend: serial
  num_probe_workers: 1
  kick: scripted
  scripted_contact_s: 1.0
  scripted_commit_lead_s: 0.3
  scripted_aim_z: 0.15

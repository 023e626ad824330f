learner:
  lr: fast

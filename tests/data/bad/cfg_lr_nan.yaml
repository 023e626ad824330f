learner:
  lr: .nan

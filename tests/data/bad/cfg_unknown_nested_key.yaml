learner:
  lrr: 0.001

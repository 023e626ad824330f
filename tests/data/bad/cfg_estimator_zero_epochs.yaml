learner:
  estimator_epochs: 0

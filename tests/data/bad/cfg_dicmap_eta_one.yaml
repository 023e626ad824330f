dicmap:
  eta: 1.0

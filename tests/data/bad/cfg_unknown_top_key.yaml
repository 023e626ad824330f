seed: 0
leage:
  iterations: 3

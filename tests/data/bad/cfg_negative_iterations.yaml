league:
  iterations: -3

env:
  launch:
    beta: 0.0

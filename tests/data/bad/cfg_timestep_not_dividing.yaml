env:
  timing:
    physics_dt: 0.003

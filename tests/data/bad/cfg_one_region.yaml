env:
  pitch:
    num_regions: 1

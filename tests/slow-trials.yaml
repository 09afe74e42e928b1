# Eight GA trials of a few seconds each, one at a time, so a test can interrupt the study.
tuning_seeds: "40000-40039"
tune:
  trials: 8
  concurrency: 1

# The paper's study with replicates: merge over configs/paper.yaml. Five independent training
# runs of every learner; the statistics and verdicts are over runs and seeds.
#   evodemo run --config configs/paper.yaml --config configs/paper-runs.yaml --workers 1
name: paper-runs
train:
  runs: 5
benchmark:
  # The GA, the oracle, also runs five times per seed (GA seeds ga_seed + 0..4): the report puts
  # the best learner's gap to it beside the GA's own spread over its seeds.
  ga_runs: 5

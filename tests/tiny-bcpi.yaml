# bcpi beside PPOBC in the small study of tests/test_results_export.py (question 3's tables),
# merged over its files: two runs of each at budgets a test affords.
learners:
  bc: 2
  ppobc: 2
  bcpi: 2
train:
  bcpi:
    simulator_steps: 5150
    seeds_per_iteration: 2
    epochs: 1

# Keep-best judged on 200 eval seeds instead of the paper's 10 (issue 42, item 4; beyond the
# paper, whose 10 stay the reference in configs/paper.yaml). Merge over configs/paper.yaml:
# the evaluations during training play 200 eval seeds (the paper's 10 are the first 10), and the
# paper's last step, the final and the best model compared, plays as many. On the JAX backend
# evaluation is a compiled program, so the 200 cost seconds a run; what they change in the kept
# model's final-seed return, and their seconds, are measured by benchmarks/keep_best_sample.py
# (docs/results/backends.md, "How many eval seeds keep-best needs"). On the JAX backend:
#   evodemo run --config configs/paper.yaml --config configs/paper-runs-jax.yaml --config configs/paper-keep-best-200.yaml --final
name: paper-keep-best-200
eval_seeds: "30000-30199"
train:
  final_eval_episodes: 200

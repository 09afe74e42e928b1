# Question 7 (docs/results/question-7.md): the paper's five learners, each with the settings its own
# tuning study chose (configs/tune-<learner>-q7.yaml), trained on the compiled backend and benchmarked
# on the 500 final seeds beside the same learners with the paper's settings (results/paper-runs-jax)
# and the GA. Merge over configs/paper.yaml, with the tuned settings after it:
#   evodemo config tuned bc=runs/q7/tune-bc dqn=runs/q7/tune-dqn dqnrb=runs/q7/tune-dqnrb \
#     ppo=runs/q7/tune-ppo ppobc=runs/q7/tune-ppobc > runs/q7/tuned-settings.yaml
#   evodemo run --config configs/paper.yaml --config configs/paper-runs-tuned.yaml \
#     --config runs/q7/tuned-settings.yaml --final --out runs/paper-runs-tuned
# The run counts are fixed here before any run trains, and each of question 7's tests is run once on
# them: 10 runs a learner. At the paper's settings the runs' final-seed means spread by about 1.1
# (PPO, the most), so ten tuned runs against the 10 to 35 of results/paper-runs-jax put a 95 %
# interval of about +/-0.8 (PPO) to +/-1.0 (DQN, 10 a side) around a tuning gain.
name: paper-runs-tuned
train:
  backend: jax
learners:
  bc: 10
  dqn: 10
  dqnrb: 10
  ppo: 10
  ppobc: 10

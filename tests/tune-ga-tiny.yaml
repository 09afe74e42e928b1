# Held-out seeds few enough for a test of `evodemo tune ga`, merged over configs/tune-ga-quick.yaml
# and tests/tiny.yaml: its held-out comparison runs the tuned and the paper's GA on every
# benchmark seed, and those files leave them at the default 100 (twice the trials' own work).
benchmark_seeds: "1-8"

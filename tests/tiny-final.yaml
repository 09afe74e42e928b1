# Final seeds few enough for an end-to-end test of --final, merged over tests/tiny-study.yaml.
final_seeds: "900000-900003"

"""What every learner and backend shares: the train settings and which of them decide a run
(`train_settings`), the job a learner is given (`training_job`), one training run from start
to finish (`lifecycle`), evaluation and keeping the best (`keep_best`), the checkpoints a
killed training resumes from (`checkpoints`), and a run directory loaded as an agent
(`loading`)."""

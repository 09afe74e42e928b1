"""The orchestrator: command line, configs, Ray fan-out of workloads, and the Parquet stores."""

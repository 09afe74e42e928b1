"""The orchestrator: command line, configs, Ray fan-out of workloads, and the Parquet stores."""

import os

# Ray decides when it is first imported whether a Ray it starts binds the machine's own address
# (RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER); a local Ray of evodemo's is this machine's alone and binds
# loopback, so the variable is set before any of evodemo's modules imports Ray (see ray_session).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

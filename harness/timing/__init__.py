"""Bus timing: cycle times, jitter, E2E, load and latency of a log, judged against limits."""

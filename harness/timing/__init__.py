"""Bus timing: cycle times, jitter, E2E, load and latency of a log, judged against limits."""

from steer_sil.harness._deprecated import forward

_OLD_NAMES = {
    "analyse": "steer_sil.harness.timing.engine",
    "build_spec": "steer_sil.harness.timing.build",
}
"""Names the module of this name exported before it became a package (they warn)."""

__getattr__ = forward(__name__, _OLD_NAMES)

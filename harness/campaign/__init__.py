"""Campaigns: many runs of scenario variants, one table."""

from steer_sil.harness._deprecated import forward

_OLD_NAMES = {
    "load_campaign": "steer_sil.harness.campaign.spec",
    "expand": "steer_sil.harness.campaign.spec",
    "run_campaign": "steer_sil.harness.campaign.run",
}
"""Names the module of this name exported before it became a package (they warn)."""

__getattr__ = forward(__name__, _OLD_NAMES)

"""Bundled campaign specs (``*.toml``), run by name with ``steer-sil campaign NAME``.

See :mod:`steer_sil.harness.campaign.run` and docs/campaigns.md for the format.
"""

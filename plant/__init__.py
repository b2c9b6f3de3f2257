"""Plant: physical models of the steering hardware (numpy and scipy; no bus, no harness)."""

if __name__ != "steer_sil.plant":  # the folder imported by its bare name, e.g. from a checkout
    raise ImportError(f"import steer_sil.plant, not {__name__}: this folder is part of steer_sil")

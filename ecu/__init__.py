"""ECU: steering control software (typed values in and out; no bus, no harness)."""

if __name__ != "steer_sil.ecu":  # the folder imported by its bare name, e.g. from a checkout
    raise ImportError(f"import steer_sil.ecu, not {__name__}: this folder is part of steer_sil")

"""Harness: everything that touches the bus, time, files and the user."""

if __name__ != "steer_sil.harness":  # the folder imported by its bare name, e.g. from a checkout
    raise ImportError(f"import steer_sil.harness, not {__name__}: this folder is part of steer_sil")

# the module paths earlier documents called public import, with a DeprecationWarning
from steer_sil.harness import _deprecated

_deprecated.install()

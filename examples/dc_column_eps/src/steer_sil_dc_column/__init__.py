"""steer-sil-dc-column: a column-assist EPS with a brushed DC motor as a steer-sil system.

An example of a system outside steer-sil's tree: its own CAN matrix
(``dc_column.dbc``), plant (:mod:`.model`, :mod:`.plant`), ECU (:mod:`.ecu`),
scenario and criteria (:mod:`.system`), registered through the entry-point group
``steer_sil.systems`` as ``dc-column``.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"

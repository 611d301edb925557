"""
System identification of a bench from bags recorded during excitation
(issue 12): regulator black boxes, the joint hydraulic resistances, the
validation report and a new bench file.  rclpy-free.

``fit_bags(bags, bench)`` is the entry point; ``identify_fit`` (:mod:`.cli`)
is the command on top.
"""

from .data import IdentificationError, Record, load_record, records_from_bags
from .fit import IdentificationResult, fit_bags, fit_records

__all__ = ["IdentificationError", "IdentificationResult", "Record", "fit_bags",
           "fit_records", "load_record", "records_from_bags"]

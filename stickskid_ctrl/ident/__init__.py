"""Identification of the layer's coefficients from logged responses."""

from .dataio import RecordFormatError, ResponseRecord, read_record, write_record
from .experiment import Excitation, Experiment, Sensor, simulate_experiment, with_layer_frequencies
from .identify import PiezoIdentification, identify_piezo
from .contact import (ContactIdentification, Identifiability, IdentifiabilityError, contact_identifiability,
                      identify_contact)
from .skid_record import SkidRecord
from .stepdata import StepData, read_step_data

__all__ = ["ResponseRecord", "RecordFormatError", "read_record", "write_record", "Excitation", "Experiment", "Sensor",
           "simulate_experiment", "with_layer_frequencies", "identify_piezo", "PiezoIdentification",
           "StepData", "SkidRecord", "read_step_data", "ContactIdentification", "Identifiability", "IdentifiabilityError",
           "contact_identifiability", "identify_contact"]

"""Identification of the layer's coefficients from logged responses."""

from .dataio import RecordFormatError, ResponseRecord, read_record, write_record
from .experiment import Excitation, Experiment, simulate_experiment, with_layer_frequencies
from .identify import PiezoIdentification, identify_piezo

__all__ = ["ResponseRecord", "RecordFormatError", "read_record", "write_record", "Excitation", "Experiment",
           "simulate_experiment", "with_layer_frequencies", "identify_piezo", "PiezoIdentification"]

"""The plant's physics: parameters, piezo layer, LuGre friction, state equations."""

from .params import MODES, Parameters
from .plant import SKID, STATE_NAMES, STATE_UNITS, STICK, Phase, SwitchKind

__all__ = ["Parameters", "MODES", "STATE_NAMES", "STATE_UNITS", "STICK", "SKID", "Phase", "SwitchKind"]

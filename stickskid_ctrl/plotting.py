"""Figures: the Fig. 14 panels of a simulated run (drawn by :meth:`stickskid_ctrl.SimulationResult.plot`)."""

from .sim.figure import plot_result

__all__ = ["plot_result"]

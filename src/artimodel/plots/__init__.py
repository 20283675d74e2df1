"""The paper's figures (matplotlib, Agg backend; importing this package does not import pyplot
until a plot function runs)."""

from .vision import plot_skeleton_panels

__all__ = ["plot_skeleton_panels"]

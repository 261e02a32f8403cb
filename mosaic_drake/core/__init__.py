"""The core layer: MOSAIC's math in numpy and plain Python, with no Drake system in it.

Module records and their LQR synthesis (``modules``), the responsibility softmax (``responsibility``)
and the one-trial tick the mixer runs (``tick``), symbols and the dominant module (``symbols``), the
symbolic belief (``symbolic``), the learner's estimator (``learning``), and the package's errors and
input checks (``errors``, imported first by the package). It imports nothing from the other layers.
"""

__all__ = ["errors", "learning", "modules", "responsibility", "symbolic", "symbols", "tick"]

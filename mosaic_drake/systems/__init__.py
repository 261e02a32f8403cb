"""The systems layer: MOSAIC as Drake systems, and the builder functions that add them.

One ``module_i`` system per module (``module``), the responsibility mixer (``mixer``), the controller
and observer as one ``Diagram`` each (``controller``), the torque noise (``noise``), the symbolic prior
(``symbolic_prior``), the online learner (``learner``), the batched engine of many trials in one system
(``batched``), the unsampled form for Drake's analysis tools (``analysis``), and the checks a builder
function makes of its ports and names (``wiring``). It imports ``core`` and ``plants`` only.
"""

__all__ = ["analysis", "batched", "controller", "learner", "mixer", "module", "noise", "symbolic_prior",
           "wiring"]

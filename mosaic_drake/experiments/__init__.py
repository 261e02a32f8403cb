"""The experiments layer: the paper's experiments, one file each, with their typed configs (``config``).

The swing-up (``swingup``: ``MakeSwingUpDiagram``, ``SwingUpRunner``), observation (``observe``),
imitation (``imitate``), the Fig. 8 sweep (``sweep``, with ``batch``, ``pool`` and the divergence
``guard``), the study of readings (``study``), learning (``learn``) and the diagrams' pictures
(``diagrams``). The command line (``mosaic_drake.cli``) sits above it.
"""

__all__ = ["batch", "config", "diagrams", "guard", "imitate", "learn", "observe", "pool", "study", "sweep",
           "swingup"]

"""The views layer: a live Meshcat or a self-contained HTML recording of any plant with MOSAIC's λ bars
(``meshcat``, ``recording``), the paper's figures (``plots``, with ``style``'s module colours), and the
pictures of the diagrams (``diagrams``). Nothing here changes a simulation's numbers.
"""

__all__ = ["diagrams", "meshcat", "plots", "recording", "style"]

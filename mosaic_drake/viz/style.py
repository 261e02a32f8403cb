"""The modules' colours and markers, shared by the Meshcat view and the figures; the plants' colours in a view."""

from pydrake.geometry import Rgba

#: One colour per module (1: hanging, 2: link 2 up, 3: link 1 up, 4: upright); more modules cycle.
MODULE_COLORS = [
    (0.85, 0.33, 0.10),
    (0.00, 0.45, 0.74),
    (0.47, 0.67, 0.19),
    (0.49, 0.18, 0.56),
    (0.93, 0.69, 0.13),
    (0.30, 0.75, 0.93),
]
#: The paper's markers for modules 1–4 (Figs. 6–7).
MODULE_MARKERS = ["x", "s", "+", "o", "^", "v"]


def module_color(i: int) -> tuple[float, float, float]:
    """The RGB colour of 1-based module ``i``."""
    return MODULE_COLORS[(i - 1) % len(MODULE_COLORS)]

#: The learner's plant in a view: (fixed to the world, moving). Greys, so that no link is mistaken for
#: a module's colour.
LEARNER_COLORS = (Rgba(0.10, 0.10, 0.10, 1.0), Rgba(0.30, 0.30, 0.33, 1.0))
#: The teacher's ghost: lighter greys (its opacity is set where it is added).
GHOST_COLORS = (Rgba(0.45, 0.45, 0.45, 1.0), Rgba(0.62, 0.62, 0.66, 1.0))

"""The package's own diagram pictures: ``mosaic-drake diagrams [--out diagrams/]``.

For the swing-up, the observer and the imitation diagrams it writes ``NAME.dot`` (see
:func:`~mosaic_drake.viz.diagrams.normalized_dot`) and ``NAME.svg`` (rendered by Graphviz's ``dot``).
"""

from pathlib import Path

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from ..storage.files import atomic_write
from ..storage.teacher import Teacher
from ..plants import plant_spec
from ..viz.diagrams import graphviz_dot, normalized_dot, render_svg
from .config import ObserveConfig, SwingUpConfig
from .observe import MakeObserverDiagram
from .swingup import MakeSwingUpDiagram


def package_diagrams() -> dict:
    """The diagrams to draw: {name: Drake Diagram}."""
    modules = plant_spec("acrobot").modules(0.002)
    teacher = Teacher(t=np.array([0.0, 1.0]), x=np.zeros((2, 4)))
    uniform = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.full((4, 2), np.log(0.25)))  # log λ̂
    return {
        "swingup": MakeSwingUpDiagram(SwingUpConfig(), modules).diagram,
        "observer": MakeObserverDiagram(teacher, ObserveConfig(), modules).diagram,
        "imitation": MakeSwingUpDiagram(SwingUpConfig(), modules, prior=uniform).diagram,
    }


def write_diagrams(out_dir="diagrams") -> list[Path]:
    """Writes NAME.dot and NAME.svg for each package diagram into ``out_dir``: all of them or none
    (every picture is rendered before the first file is written, so a missing or failing Graphviz
    leaves ``out_dir`` as it was)."""
    graphviz_dot()  # before any work
    files = {}
    for name, diagram in package_diagrams().items():
        dot = normalized_dot(diagram)
        files[f"{name}.dot"], files[f"{name}.svg"] = dot, render_svg(dot)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [atomic_write(out / name, data) for name, data in files.items()]

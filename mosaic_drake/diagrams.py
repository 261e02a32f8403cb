"""Pictures of the diagrams the package builds, from Drake's ``GetGraphvizString``.

``mosaic-drake diagrams [--out diagrams/]`` writes, for the swing-up, the observer and the imitation
diagrams, ``NAME.dot`` (Drake's Graphviz text with its system ids renumbered in order of appearance,
so the same code gives the same bytes) and ``NAME.svg`` rendered by Graphviz's ``dot``. Each SVG
carries the SHA-256 of its DOT text in a comment, so a test can tell whether a committed picture still
matches the code without depending on the Graphviz version.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from .errors import MosaicError
from .files import atomic_write

_ID = re.compile(r"\b(s|_|cluster)(\d+)(diagram|subsystems)?\b")


def normalized_dot(diagram, max_depth: int = 1) -> str:
    """``diagram.GetGraphvizString`` made reproducible.

    Drake numbers systems by creation order across the whole process and lists connections in an
    order that varies from build to build; here the ids are renumbered 0, 1, … in order of appearance
    (the node declarations come first, in subsystem order) and each run of edge lines is sorted.
    """
    ids: dict[str, int] = {}

    def renumber(match):
        ids.setdefault(match.group(2), len(ids))
        return f"{match.group(1)}{ids[match.group(2)]}{match.group(3) or ''}"

    lines = _ID.sub(renumber, diagram.GetGraphvizString(max_depth=max_depth)).split("\n")
    out, edges = [], []
    for line in lines + [""]:
        if " -> " in line:
            edges.append(line)
            continue
        out += sorted(edges, key=lambda e: [int(n) for n in re.findall(r"\d+", e)])
        edges = []
        out.append(line)
    return "\n".join(out[:-1])


def package_diagrams() -> dict:
    """The diagrams to draw: {name: Drake Diagram}."""
    from .acrobot import acrobot_modules
    from .observer import ObserveConfig, build_observer_diagram
    from .swingup import SwingUpConfig, SwingUpRunner
    from .teacher import Teacher

    modules = acrobot_modules(0.002)
    teacher = Teacher(t=np.array([0.0, 1.0]), x=np.zeros((2, 4)))
    uniform = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.full((4, 2), 0.25))
    return {
        "swingup": SwingUpRunner(SwingUpConfig(), modules).diagram,
        "observer": build_observer_diagram(teacher, ObserveConfig(), modules)[0],
        "imitation": SwingUpRunner(SwingUpConfig(), modules, prior=uniform).diagram,
    }


def dot_digest(dot: str) -> str:
    return hashlib.sha256(dot.encode()).hexdigest()


def render_svg(dot: str) -> bytes:
    """Renders DOT text with Graphviz's ``dot`` and stamps the DOT's SHA-256 into the SVG."""
    exe = shutil.which("dot")
    if exe is None:
        raise MosaicError(
            "Rendering diagrams needs Graphviz's `dot` on PATH (Debian: apt-get install graphviz)."
        )
    svg = subprocess.run([exe, "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout
    stamp = f"<!-- mosaic_drake dot-sha256: {dot_digest(dot)} -->\n".encode()
    head, sep, rest = svg.partition(b"<svg")
    return head + stamp + sep + rest


def svg_digest(svg: bytes) -> str | None:
    """The DOT digest stamped into an SVG by :func:`render_svg`, or None."""
    match = re.search(rb"mosaic_drake dot-sha256: ([0-9a-f]{64})", svg)
    return match.group(1).decode() if match else None


def write_diagrams(out_dir="diagrams") -> list[Path]:
    """Writes NAME.dot and NAME.svg for each package diagram into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, diagram in package_diagrams().items():
        dot = normalized_dot(diagram)
        atomic_write(out / f"{name}.dot", dot)
        atomic_write(out / f"{name}.svg", render_svg(dot))
        written += [out / f"{name}.dot", out / f"{name}.svg"]
    return written

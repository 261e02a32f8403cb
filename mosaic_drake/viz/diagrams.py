"""Pictures of Drake diagrams, from Drake's ``GetGraphvizString``, made reproducible.

:func:`normalized_dot` gives Drake's Graphviz text with its system ids renumbered in order of
appearance, so the same code gives the same bytes; :func:`render_svg` renders it with Graphviz's
``dot`` and stamps the SHA-256 of the DOT text into the SVG, so a test can tell whether a committed
picture still matches the code without depending on the Graphviz version.
"""

import hashlib
import re
import shutil
import subprocess

from ..core.errors import MosaicError

_ID = re.compile(r"\b(s|_|clusters|cluster)(\d+)(diagram|subsystems|in|out)?\b")


def normalized_dot(diagram, max_depth: int = 2) -> str:
    """``diagram.GetGraphvizString`` made reproducible (two levels deep by default: the experiment's
    systems and, inside the MOSAIC controller or observer, ``module_1`` … ``module_n`` and the mixer).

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


def dot_digest(dot: str) -> str:
    return hashlib.sha256(dot.encode()).hexdigest()


def graphviz_dot() -> str:
    """The path of Graphviz's ``dot``; refused (one sentence) when it is not on PATH. Call it before
    writing any of a set of pictures, so that none is written when they cannot all be."""
    exe = shutil.which("dot")
    if exe is None:
        raise MosaicError(
            "Rendering diagrams needs Graphviz's `dot` on PATH (Debian: apt-get install graphviz)."
        )
    return exe


def render_svg(dot: str) -> bytes:
    """Renders DOT text with Graphviz's ``dot`` and stamps the DOT's SHA-256 into the SVG.

    Raises:
        MosaicError: no ``dot`` on PATH, or ``dot`` failed (its first line of error output named).
    """
    exe = graphviz_dot()
    try:
        done = subprocess.run([exe, "-Tsvg"], input=dot.encode(), capture_output=True)
    except OSError as exc:
        raise MosaicError(f"Graphviz's dot ({exe}) could not be run: {exc.strerror or exc}.") from None
    if done.returncode != 0 or not done.stdout:
        why = (done.stderr.decode(errors="replace").strip().splitlines() or [f"exit status {done.returncode}"])[0]
        raise MosaicError(f"Graphviz's dot ({exe}) failed to render a diagram: {why}")
    svg = done.stdout
    stamp = f"<!-- mosaic_drake dot-sha256: {dot_digest(dot)} -->\n".encode()
    head, sep, rest = svg.partition(b"<svg")
    return head + stamp + sep + rest


def svg_digest(svg: bytes) -> str | None:
    """The DOT digest stamped into an SVG by :func:`render_svg`, or None."""
    match = re.search(rb"mosaic_drake dot-sha256: ([0-9a-f]{64})", svg)
    return match.group(1).decode() if match else None

"""The committed diagram pictures match the code that builds the diagrams."""

import shutil
from pathlib import Path

import pytest

from mosaic_drake.experiments.diagrams import package_diagrams
from mosaic_drake.viz.diagrams import dot_digest, normalized_dot, render_svg, svg_digest

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"


@pytest.fixture(scope="module")
def dots():
    return {name: normalized_dot(d) for name, d in package_diagrams().items()}


def test_committed_pictures_match_the_code(dots):
    for name, dot in dots.items():
        committed = (DIAGRAMS / f"{name}.dot").read_text()
        assert committed == dot, f"diagrams/{name}.dot is stale: run `mosaic-drake diagrams`"
        assert svg_digest((DIAGRAMS / f"{name}.svg").read_bytes()) == dot_digest(dot), (
            f"diagrams/{name}.svg was not rendered from the current {name}.dot: run `mosaic-drake diagrams`")


def test_ids_do_not_depend_on_what_was_built_before(dots):
    from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner

    SwingUpRunner(SwingUpConfig())  # shifts Drake's system ids
    assert normalized_dot(package_diagrams()["swingup"]) == dots["swingup"]


def test_rendering_is_byte_for_byte_reproducible(dots):
    if shutil.which("dot") is None:
        pytest.skip("Graphviz's dot is not installed (Debian: apt-get install graphviz)")
    assert render_svg(dots["observer"]) == render_svg(dots["observer"])
    assert svg_digest(render_svg(dots["observer"])) == dot_digest(dots["observer"])

"""Every code block of the README runs.

The README's fenced blocks are read from the file itself; each becomes one test, run in a fresh temporary
working folder (so everything it writes goes there), by its language:

- ``python``: the block, as a script, in a process of its own; it must exit 0.
- ``bash``: each command, in order (``a && b`` as a then b; a line ending in ``&`` in the background,
  killed when the block is done); each must exit 0. Commands in ``SKIPPED`` do not run here, for the
  reason given there (each runs in CI elsewhere); ``SLOW`` ones run in the slow tier.
- ``yaml`` and ``toml``: written to a file and used as the prose beside them says (``CONFIGS``).
- no language: the command-line synopsis: every flag it lists is one its command's ``--help`` lists.

Documented substitutions: ``.venv/bin/`` is the virtual environment running the tests (``.ci/run``'s
is ``.venv-ci``), and ``mosaic-drake`` is found on ``PATH`` from there; ``mypkg.furuta`` is a copy of
``tests/plants/furuta.py`` in the working folder (the README's own example of an outside plant); the Dask
example's fixed port 8786 becomes a free one (another cluster may hold 8786); ``notebooks/`` is a copy
of the repository's (a notebook writes beside itself); a sweep on a YAML scenario
runs 2 trials per cell on 1 worker instead of 50 on all. A block of a language not handled here fails,
naming itself, so a new example is never silently left out.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from .storage.test_lost_work import _start

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent
HANG = 900.0  # seconds: only catches a hang

# Commands that do not run inside the test suite, and why; each runs in CI all the same.
SKIPPED = {
    "python3 -m venv .venv": ".ci/run makes a fresh virtual environment (.venv-ci) the same way",
    ".venv/bin/pip install -e '.[test]'": ".ci/run installs the test extra into its fresh environment",
    ".venv/bin/python -m pytest -q": "the test suite itself: .ci/run runs it (here it would recurse)",
    ".venv/bin/python -m pytest -q -m slow --dist loadgroup": "the slow tier itself: .ci/run runs it (here it would recurse)",
    ".venv/bin/pip install -e '.[notebooks]'": "would change the environment running the tests; the test extra "
                                               "holds the notebooks extra (test_the_notebooks_extra_is_tested)",
}
# Commands of the slow tier (about a minute here): the default 700-trial sweep, on a Dask cluster.
NOTEBOOK = ".venv/bin/jupyter nbconvert --to html --execute --output-dir mosaic-output/notebooks notebooks/01_swingup.ipynb"
SLOW = {".venv/bin/mosaic-drake sweep --scheduler tcp://127.0.0.1:8786", NOTEBOOK}
# What the prose says a command writes (in its working folder).
WRITES = {
    ".venv/bin/mosaic-drake swingup": ["mosaic-output/swingup.png", "mosaic-output/swingup.html"],
    ".venv/bin/mosaic-drake sweep --scheduler tcp://127.0.0.1:8786": [
        "mosaic-output/sweep/sweep.csv", "mosaic-output/sweep/sweep.json", "mosaic-output/sweep/sweep.png",
        "mosaic-output/sweep/trials.csv"],
    NOTEBOOK: ["mosaic-output/notebooks/01_swingup.html", "notebooks/mosaic-output/01_swingup.html"],
}
# What the prose says a written file shows: the notebook's page, its recording inline.
SHOWS = {NOTEBOOK: ("mosaic-output/notebooks/01_swingup.html", r'<iframe [^>]*srcdoc="&lt;!DOCTYPE html')}


@dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence
    lang: str
    text: str

    @property
    def id(self) -> str:
        first = next((ln for ln in self.text.splitlines() if ln.strip()), "")
        return f"{self.lang or 'synopsis'}@{self.line}:{first.strip()[:48]}"


def readme_blocks(text: str) -> list[Block]:
    """The fenced blocks (``` or ~~~, indented ones inside list items too), their indent removed."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        opening = re.match(r"^(\s*)(`{3,}|~{3,})\s*([\w+-]*)\s*$", lines[i])
        if not opening:
            i += 1
            continue
        indent, fence, lang = opening.groups()
        body, j = [], i + 1
        while j < len(lines) and not re.match(rf"^\s*{re.escape(fence)}\s*$", lines[j]):
            body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
            j += 1
        assert j < len(lines), f"README.md:{i + 1}: a fence that never closes"
        blocks.append(Block(i + 1, lang.lower(), "\n".join(body) + "\n"))
        i = j + 1
    return blocks


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))


def _commands(script: str) -> list[str]:
    """A shell block's commands: one per line, comments dropped, ``a && b`` split."""
    commands = []
    for line in script.splitlines():
        line = re.sub(r"(^|\s)#.*$", "", line).strip()
        commands += [c.strip() for c in line.split("&&") if c.strip()]
    return commands


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    """The block's working folder, with ``mypkg.furuta`` (the README's outside plant) and a copy of the
    repository's notebooks in it."""
    work = tmp_path / "work"
    shutil.copytree(ROOT / "notebooks", work / "notebooks", ignore=shutil.ignore_patterns("mosaic-output"))
    (work / "mypkg").mkdir(parents=True)
    (work / "mypkg" / "__init__.py").write_text("")
    shutil.copy(ROOT / "tests" / "plants" / "furuta.py", work / "mypkg" / "furuta.py")
    monkeypatch.chdir(work)
    return work


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return dict(env, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg", **extra)


def _run(command: str, cwd: Path, env: dict | None = None, log: Path | None = None):
    """Run one shell command (``exec``: the command itself dies with the test, tests/test_no_survivors.py);
    with a log, in the background (its output to the log), returning the process."""
    if log is not None:
        with open(log, "w") as out:
            return _start(["bash", "-c", f"exec {command}"], cwd=cwd, env=env or _env(), stdout=out,
                          stderr=subprocess.STDOUT)
    proc = _start(["bash", "-c", f"exec {command}"], cwd=cwd, env=env or _env())
    try:
        out, err = proc.communicate(timeout=HANG)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, f"`{command}` exited {proc.returncode}:\n{err[-4000:]}"
    return out


def _substitute(command: str, port: int) -> str:
    command = re.sub(r"(?<![\w/.-])\.venv/bin/", f"{BIN}/", command)
    return command.replace(":8786", f":{port}").replace("--port 8786", f"--port {port}")


def run_shell(block: Block, cwd: Path) -> None:
    port, background = _free_port(), []
    try:
        for n, command in enumerate(_commands(block.text)):
            if command in SKIPPED:
                print(f"skipped `{command}`: {SKIPPED[command]}")
            elif command.endswith("&"):
                background.append(_run(_substitute(command[:-1].strip(), port), cwd, log=cwd.parent / f"{n}.log"))
            else:
                print(_run(_substitute(command, port), cwd))
                missing = [f for f in WRITES.get(command, []) if not (cwd / f).is_file()]
                assert not missing, f"`{command}` did not write {missing}"
                if command in SHOWS:
                    file, pattern = SHOWS[command]
                    assert re.search(pattern, (cwd / file).read_text(encoding="utf-8")), f"{file}: no {pattern}"
    finally:
        for proc in background:  # the process group: a dask worker's nanny and its worker together
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=60)


# --- the YAML and TOML blocks, used as the prose beside them says -----------------------------------

def _scenario_s_yaml(cwd: Path) -> None:
    # "mosaic-drake swingup --config s.yaml --json prints the same as
    #  mosaic-drake swingup --R 0.001 --seed 3 --duration 20 --json"
    from_file = _run("mosaic-drake swingup --config s.yaml --json", cwd)
    from_flags = _run("mosaic-drake swingup --R 0.001 --seed 3 --duration 20 --json", cwd)
    assert json.loads(from_file) and from_file == from_flags


def _sweep_yaml(cwd: Path) -> None:
    _run("mosaic-drake sweep --config sweep.yaml --trials 2 --workers 1 --no-progress --out sweep --json", cwd)
    written = json.loads((cwd / "sweep" / "sweep.json").read_text())
    assert "mypkg.furuta:PLANT" in json.dumps(written)
    assert sorted({cell["R"] for cell in written["cells"]}) == [0.0006]


def _entry_point_toml(block: Block, cwd: Path) -> None:
    # An installed distribution declaring the entry points, made by hand (what pip writes from them).
    points = tomllib.loads(block.text)["project"]["entry-points"]
    site = cwd.parent / "site"
    info = site / "mypkg_plants-0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mypkg-plants\nVersion: 0\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{name} = {target}\n" for name, target in entries.items())
        for group, entries in points.items()))
    shutil.copytree(cwd / "mypkg", site / "mypkg")
    env = _env(PYTHONPATH=str(site))
    (name, target), = points["mosaic_drake.plants"].items()
    # "then: --plant furuta": the same modules as naming the module itself.
    assert _run(f"mosaic-drake modules --plant {name} --json", cwd, env) == \
        _run(f"mosaic-drake modules --plant {target} --json", cwd, env)


CONFIGS = {  # the block's first line -> how the prose uses it
    "# s.yaml": ("s.yaml", _scenario_s_yaml, False),
    "# sweep.yaml": ("sweep.yaml", _sweep_yaml, True),  # a sweep: the slow tier
}


# --- the tests -------------------------------------------------------------------------------------

def _marks(block: Block):
    slow = False
    if block.lang in ("bash", "sh", "shell", "console"):
        slow = any(c in SLOW for c in _commands(block.text))
    elif block.lang == "yaml":
        slow = CONFIGS.get(block.text.splitlines()[0].strip(), (None, None, False))[2]
    return [pytest.mark.slow] if slow else []


@pytest.mark.parametrize("block", [pytest.param(b, id=b.id, marks=_marks(b)) for b in BLOCKS])
def test_readme_block_runs(block: Block, cwd: Path, tmp_path: Path):
    if block.lang == "python":
        script = tmp_path / "block.py"
        script.write_text(block.text)
        print(_run(f"{shlex.quote(sys.executable)} {shlex.quote(str(script))}", cwd))
    elif block.lang in ("bash", "sh", "shell"):
        run_shell(block, cwd)
    elif block.lang == "yaml":
        first = block.text.splitlines()[0].strip()
        assert first in CONFIGS, f"README.md:{block.line}: say in tests/test_readme.py how to run this YAML"
        name, use, _ = CONFIGS[first]
        (cwd / name).write_text(block.text)
        use(cwd)
    elif block.lang == "toml" and "mosaic_drake.plants" in block.text:
        _entry_point_toml(block, cwd)
    elif block.lang == "" and block.text.lstrip().startswith("mosaic-drake "):
        _synopsis(block, cwd)
    else:
        pytest.fail(f"README.md:{block.line}: a {block.lang or 'plain'} block tests/test_readme.py cannot run")


HELP = """
import contextlib, io, json, sys
from mosaic_drake.cli import main  # what the mosaic-drake script runs
texts = {}
for command in sys.argv[1:]:
    with contextlib.redirect_stdout(io.StringIO()) as text, contextlib.suppress(SystemExit):
        main([command, "--help"])
    texts[command] = text.getvalue()
print(json.dumps(texts))
"""


def _synopsis(block: Block, cwd: Path) -> None:
    usage: dict[str, str] = {}
    for line in block.text.splitlines():
        if line.startswith("mosaic-drake "):
            command = line.split()[1]
        usage[command] = usage.get(command, "") + line
    script = cwd.parent / "help.py"
    script.write_text(HELP)
    helps = json.loads(_run(f"{shlex.quote(sys.executable)} {script} {' '.join(usage)}", cwd))
    for command, text in usage.items():
        assert "usage:" in helps[command], helps[command]
        missing = [f for f in re.findall(r"--[a-z][a-z-]*", text)
                   if not re.search(rf"{f}(?![a-z-])", helps[command])]
        assert not missing, f"mosaic-drake {command}: the README lists {missing}, --help does not"


def test_the_readme_has_the_blocks_this_file_runs():
    # A block this file knows by name and the README no longer has is a stale entry here.
    commands = {c for b in BLOCKS if b.lang == "bash" for c in _commands(b.text)}
    assert set(SKIPPED) | SLOW | set(WRITES) <= commands, (set(SKIPPED) | SLOW | set(WRITES)) - commands
    firsts = {b.text.splitlines()[0].strip() for b in BLOCKS if b.lang == "yaml"}
    assert set(CONFIGS) <= firsts, set(CONFIGS) - firsts
    assert any(b.lang == "python" for b in BLOCKS)


def test_the_notebooks_extra_is_tested():
    # The test extra holds every requirement of the notebooks extra, so CI runs the notebooks with them.
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["notebooks"] and set(extras["notebooks"]) <= set(extras["test"])


INLINE_CONFIG = re.compile(r"`((?:SwingUp|Observe|Sweep|Learn)Config\([^`]*\))`")


def test_the_readme_inline_configs_construct():
    # The prose's own config expressions, e.g. SwingUpConfig(simulator=default_simulator(...)), made as
    # written (``s`` is the prose's "seeds 0-7").
    import mosaic_drake
    from mosaic_drake.experiments import config

    names = {n: getattr(config, n) for n in dir(config) if not n.startswith("_")}
    names.update({n: getattr(mosaic_drake, n) for n in mosaic_drake.__all__}, s=0)
    found = INLINE_CONFIG.findall(README.read_text(encoding="utf-8"))
    assert found
    for expression in found:
        made = eval(expression, dict(names))  # noqa: S307: the README's own text
        assert type(made).__name__ == expression.split("(")[0], expression

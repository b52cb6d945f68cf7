"""The documentation's examples run as written: every ```python block of README.md and
docs/**/*.md, each in a fresh namespace, the blocks of one file in one new interpreter (so that
they share compiled programs, as a reader's session would). ```bash blocks are commands and are
not run. Also: the README stays a front page, and its links point at files that exist."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)

RUNNER = r"""
import sys, traceback
blocks = {blocks!r}
for i, code in enumerate(blocks):
    try:
        exec(compile(code, f"{name} block {{i + 1}}", "exec"), {{"__name__": "__main__"}})
    except BaseException:
        traceback.print_exc()
        sys.exit(f"{name}: python block {{i + 1}} of {{len(blocks)}} failed")
"""


def python_blocks(path: Path) -> list[str]:
    return BLOCK.findall(path.read_text())


WITH_CODE = [p for p in DOCS if python_blocks(p)]


def test_the_docs_have_examples():
    names = {p.relative_to(ROOT).as_posix() for p in WITH_CODE}
    assert {"README.md", "docs/physics.md", "docs/observer.md"} <= names, names


@pytest.mark.parametrize("path", WITH_CODE, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_python_blocks_run_as_written(path, tmp_path):
    name = path.relative_to(ROOT).as_posix()
    script = RUNNER.format(blocks=python_blocks(path), name=name)
    p = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=1200)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    if name == "README.md":  # the outputs the README says its examples print
        quoted = re.findall(r"prints `([^`]+)`", path.read_text())
        lines = p.stdout.splitlines()
        assert quoted and len(quoted) <= len(lines), (quoted, p.stdout)
        for q in quoted:
            assert any(line.startswith(q.removesuffix("...")) for line in lines), (q, p.stdout)


def test_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert "\n## Which agent to use\n" in text


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(path):
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text()):
        if "://" in target:
            continue
        assert (path.parent / target).exists(), f"{path.name}: broken link {target}"

"""Every Python block in README.md and docs/*.md runs as written, from an empty
folder, in a child process; and every relative link or image in them points at
a file (and heading) that exists.

A block is a fenced block whose info string is exactly ``python``.  A block
that cannot run as written (it needs a study's output, or takes minutes) is
fenced ``python no-run`` and says why in its first line; there are few
(`MAX_NO_RUN`).  The blocks use tiny models, so with a warm Taichi kernel cache
the whole file takes seconds per block.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
MAX_NO_RUN = 3
BLOCK_TIMEOUT_S = 600      # a cold kernel cache compiles the relaxation: minutes on 2 cores


def blocks(kind: str) -> list[tuple[str, str]]:
    """(id 'page:line', code) of every fenced block whose info string is ``kind``."""
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in FENCE.finditer(text):
            if m.group(1).strip() == kind:
                line = text.count("\n", 0, m.start()) + 1
                out.append((f"{page.relative_to(ROOT)}:{line}", m.group(2)))
    return out


RUNNABLE = blocks("python")


def test_the_pages_have_python_blocks_and_few_are_not_run():
    ids = [i for i, _ in RUNNABLE]
    assert any(i.startswith("README.md:") for i in ids), ids
    assert len(RUNNABLE) >= 5, ids
    skipped = blocks("python no-run")
    assert len(skipped) <= MAX_NO_RUN, [i for i, _ in skipped]
    for where, code in skipped:     # each says why it is not run
        first = code.lstrip().splitlines()[0]
        assert first.startswith("#") and "not run" in first, f"{where}: {first!r}"


@pytest.mark.parametrize("where,code", RUNNABLE, ids=[i for i, _ in RUNNABLE])
def test_python_block_runs_from_an_empty_folder(where, code, tmp_path):
    script = tmp_path / "block.py"   # a file, not -c: Taichi reads kernels' source from it
    script.write_text(code)
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
    assert proc.returncode == 0, f"{where} failed:\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, f"{where}:\n{proc.stderr[-3000:]}"


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces → '-'."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text())
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


def test_relative_links_and_figures_exist():
    broken = []
    for page in PAGES:
        text = FENCE.sub("", page.read_text())
        for m in LINK.finditer(text):
            target = m.group(1)
            if re.match(r"[a-z]+:", target):
                continue               # http(s):, mailto:
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, broken


def test_slug_matches_githubs_rule():
    assert slug("Python API (for reuse, e.g. estimation–exploration)") == \
        "python-api-for-reuse-eg-estimationexploration"
    assert slug("JSON result of `solve`") == "json-result-of-solve"

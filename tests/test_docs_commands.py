"""Every `$ command` shown in the docs is executed here, so the docs cannot rot.

In fenced blocks of README.md and docs/*.md, a line `$ pipeline ...  # exit N` is run from the
repository root (with runs/ redirected to a temporary folder per document); the lines after it, up to the next
`$` line or the end of the block, must each appear in its output.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def commands() -> list[tuple[str, int, str, int, list[str]]]:
    out = []
    for doc in DOCS:
        in_block = False
        current = None
        for n, line in enumerate(doc.read_text().splitlines(), start=1):
            if line.startswith("```"):
                if current:
                    out.append(current)
                    current = None
                in_block = not in_block
                continue
            if not in_block:
                continue
            if line.startswith("$ "):
                if current:
                    out.append(current)
                cmd, _, comment = line[2:].partition("  # ")
                m = re.search(r"exit (\d+)", comment)
                current = (doc.name, n, cmd.strip(), int(m.group(1)) if m else 0, [])
            elif current and line.strip():
                current[4].append(line.strip())
    return out


CMDS = commands()
_RUNS: dict[str, Path] = {}  # one runs/ folder per document, so its commands can use each other's files


def test_docs_have_executed_commands():
    assert len(CMDS) >= 5


@pytest.mark.parametrize("doc,line,cmd,code,expect", CMDS, ids=[f"{c[0]}:{c[1]}" for c in CMDS])
def test_doc_command(tmp_path_factory, doc, line, cmd, code, expect):
    runs = _RUNS.setdefault(doc, tmp_path_factory.mktemp(doc.replace(".", "_")))
    argv = shlex.split(cmd.replace("runs/", f"{runs}/runs/"))
    if argv[0] == "pipeline":
        argv = [sys.executable, "-m", "pipeline_core.cli", *argv[1:]]
    elif argv[0] == "python":
        argv = [sys.executable, *argv[1:]]
    env = {**os.environ, "COLUMNS": "200"}
    r = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    output = r.stdout + r.stderr
    assert r.returncode == code, f"{doc}:{line}: `{cmd}` exited {r.returncode}, expected {code}\n{output[-3000:]}"
    for want in expect:
        assert want in output, f"{doc}:{line}: `{cmd}` did not print {want!r}\n{output[-3000:]}"

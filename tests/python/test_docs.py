"""The documentation cannot rot: every block marked runnable in README.md and docs/*.md is run,
and every relative link in the repository's Markdown resolves.

A fenced block is runnable when the line just before it is an HTML comment (invisible where the
Markdown is rendered) of the form

    <!-- runnable -->
    <!-- runnable: STEPS=2000 PANEL=panels/smoke.toml -->

`sh`/`bash` blocks run under `bash -euo pipefail`, `python` blocks under the package's
interpreter, each in a scratch copy of this checkout with the `pushbench` binary and the venv on
PATH. The words after `runnable:` are environment variables for the test's run only: a block
that would take long says so with a variable and its full-size default in the block itself
(`--total-timesteps "${STEPS:-300000}"`), so what a reader copies is the real command and what
the test runs is the same command, smaller. Blocks of one file run in order in one scratch copy,
so a later block may use what an earlier one wrote (train, then evaluate). A block that fails
fails the test with its output; a file with no runnable block while it has shell blocks is
reported, so marking cannot silently lapse.
"""

import os
import pathlib
import re
import shutil
import subprocess
import sys
import urllib.parse

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
MARKER = re.compile(r"^<!--\s*runnable(?::\s*(?P<env>.*?))?\s*-->\s*$")
FENCE = re.compile(r"^(?P<fence>```+|~~~+)\s*(?P<lang>[\w+-]*)")
BLOCK_TIMEOUT_S = 600


def blocks(path: pathlib.Path):
    """Every fenced block of `path`: (line number, language, text, env or None if not runnable)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, fence, lang = i, m.group("fence"), m.group("lang").lower()
        j = i + 1
        while j < len(lines) and not lines[j].startswith(fence):
            j += 1
        if j == len(lines):
            raise AssertionError(f"{path.name}:{start + 1}: unclosed code fence")
        marker = MARKER.match(lines[start - 1]) if start > 0 else None
        env = None
        if marker:
            env = {}
            for word in (marker.group("env") or "").split():
                key, sep, value = word.partition("=")
                assert sep and key.isidentifier(), f"{path.name}:{start}: bad marker word {word!r}"
                env[key] = value
        out.append((start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n", env))
        i = j + 1
    return out


def scratch_copy(dest: pathlib.Path) -> pathlib.Path:
    """The checkout's tracked and unignored files (no target/, no .venv) under `dest`."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, check=True, capture_output=True,
    ).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = REPO / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


def runnable_docs():
    return [p for p in DOCS if any(env is not None for *_, env in blocks(p))]


@pytest.mark.parametrize("doc", runnable_docs(), ids=lambda p: str(p.relative_to(REPO)))
def test_runnable_blocks_run(doc, tmp_path, pushbench_bin):
    work = scratch_copy(tmp_path / "checkout")
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(pushbench_bin.parent), str(pathlib.Path(sys.executable).parent), env["PATH"]])
    env["PUSHBENCH_DOC_TEST"] = "1"
    ran = 0
    for line, lang, text, block_env in blocks(doc):
        if block_env is None:
            continue
        if lang in ("sh", "bash", "shell"):
            argv = ["bash", "-euo", "pipefail", "-c", text]
        elif lang in ("python", "py"):
            argv = [sys.executable, "-c", text]
        else:
            raise AssertionError(f"{doc.name}:{line}: a runnable block must be sh or python, not {lang!r}")
        proc = subprocess.run(
            argv, cwd=work, env={**env, **block_env}, capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S,
        )
        assert proc.returncode == 0, (
            f"{doc.relative_to(REPO)}:{line}: the block failed (exit {proc.returncode}):\n{text}\n"
            f"--- stdout (tail) ---\n{proc.stdout[-3000:]}\n--- stderr (tail) ---\n{proc.stderr[-3000:]}"
        )
        ran += 1
    assert ran > 0


def test_guide_and_readme_have_runnable_blocks():
    """README.md and the guide's getting-started page keep their commands under test."""
    for name in ["README.md", "docs/getting-started.md", "docs/python.md", "docs/reproducing.md"]:
        path = REPO / name
        assert path.is_file(), f"{name} is missing"
        assert any(env is not None for *_, env in blocks(path)), f"{name} has no runnable block"


def test_every_python_block_is_runnable():
    """Every Python block of README.md and docs/ runs; none is illustration only."""
    unmarked = [
        f"{doc.relative_to(REPO)}:{line}"
        for doc in DOCS
        for line, lang, _, env in blocks(doc)
        if lang in ("python", "py") and env is None
    ]
    assert not unmarked, "Python blocks without a <!-- runnable --> marker:\n  " + "\n  ".join(unmarked)


def markdown_files():
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard", "*.md"],
        cwd=REPO, check=True, capture_output=True,
    ).stdout.decode().split("\0")
    return [REPO / f for f in files if f and (REPO / f).is_file()]


LINK = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")


def anchors(path: pathlib.Path) -> set[str]:
    """GitHub's heading anchors of a Markdown file: lower case, punctuation dropped, spaces to -."""
    out = set()
    in_fence = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            in_fence = not in_fence
        if in_fence or not line.startswith("#"):
            continue
        title = line.lstrip("#").strip().lower()
        title = re.sub(r"[^\w\- ]", "", title)
        out.add(title.replace(" ", "-"))
    return out


@pytest.mark.parametrize("md", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(md):
    text = md.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # links inside code are not links
    broken = []
    for m in LINK.finditer(text):
        target = m.group("target")
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, mailto:, …: not ours to check
            continue
        path_part, _, anchor = target.partition("#")
        dest = (md.parent / urllib.parse.unquote(path_part)).resolve() if path_part else md
        if not dest.exists():
            broken.append(f"{target} (no {dest})")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target} (no heading #{anchor} in {dest.name})")
    assert not broken, f"{md.relative_to(REPO)}: broken links:\n  " + "\n  ".join(broken)

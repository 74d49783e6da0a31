#!/usr/bin/env python3
"""Fails when a Rust file imports another that imports it back, directly or through others.

Why a script: cargo already refuses a cycle between crates' normal dependencies, but not one
between the files of a crate, nor one closed through a dev-dependency. This reads every
`crates/*/src/**/*.rs`, resolves each `crate::`, `super::` and `self::` path (in `use`
statements, brace groups included, and in code) to the file that defines it — following a
module's `pub use` re-exports to the file they name, since a facade is not an import — and
reports each strongly connected component of more than one file. It also checks the crate
graph of `crates/*/Cargo.toml`, dev-dependencies included.

    python3 scripts/import_cycles.py [ROOT]      # exit 1 and the cycles, or exit 0

Comments and string literals are stripped before paths are read, so a path in a doc comment
is no import.
"""

from __future__ import annotations

import pathlib
import re
import sys
import tomllib
from dataclasses import dataclass, field

IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def strip_comments_and_strings(src: str) -> str:
    """The source with comments, string and char literals replaced by spaces (newlines kept)."""
    out: list[str] = []
    i, n = 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif (m := re.match(r'b?r(#*)"', src[i:])) and (i == 0 or not IDENT.match(src[i - 1])):
            end = '"' + m.group(1)
            j = src.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "'":
            # A char literal ('a', '\n', '\u{1F}') or a lifetime ('a): only the former is skipped.
            m = re.match(r"'(\\.[^']*|[^'\\])'", src[i:])
            if m:
                out.append(" " * m.end())
                i += m.end()
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


@dataclass
class Module:
    path: tuple[str, ...]  # ("crate", "a", "b")
    file: str  # the file that holds its code (inline modules: the enclosing file)
    children: set[str] = field(default_factory=set)
    reexports: dict[str, tuple[str, ...]] = field(default_factory=dict)  # name -> absolute path


@dataclass
class Reference:
    file: str
    module: tuple[str, ...]  # the module the reference is written in
    path: list[str]  # as written: ["crate", "a", "B"], ["super", "x"], ["child", "Y"]
    is_use: bool
    is_pub_use: bool


def file_module_path(src_dir: pathlib.Path, file: pathlib.Path) -> tuple[str, ...]:
    rel = file.relative_to(src_dir).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] in ("lib", "main", "mod"):
        parts = parts[:-1]
    return ("crate", *parts)


def parse_use_tree(text: str, pos: int, prefix: list[str]) -> tuple[list[list[str]], int]:
    """Parses a use tree at `pos` (after `use`): returns the expanded paths and the end."""
    paths: list[list[str]] = []
    segs = list(prefix)

    def skip_ws(p: int) -> int:
        while p < len(text) and text[p].isspace():
            p += 1
        return p

    pos = skip_ws(pos)
    if text.startswith("::", pos):  # `use ::std::…`
        pos = skip_ws(pos + 2)
    while True:
        pos = skip_ws(pos)
        if pos < len(text) and text[pos] == "{":
            pos += 1
            while True:
                pos = skip_ws(pos)
                if pos < len(text) and text[pos] == "}":
                    pos += 1
                    break
                sub, pos = parse_use_tree(text, pos, segs)
                paths.extend(sub)
                pos = skip_ws(pos)
                if pos < len(text) and text[pos] == ",":
                    pos += 1
            return paths, pos
        if pos < len(text) and text[pos] == "*":
            paths.append(segs + ["*"])
            return paths, pos + 1
        m = IDENT.match(text, pos)
        if not m:
            if segs:
                paths.append(segs)
            return paths, pos
        name = m.group(0)
        pos = m.end()
        if name == "self" and len(segs) > 0 and segs == list(prefix):
            # `{self, …}` inside a group: the group's prefix itself.
            paths.append(segs)
            return paths, pos
        segs.append(name)
        pos = skip_ws(pos)
        if text.startswith("::", pos):
            pos += 2
            continue
        # `as Alias` ends the path.
        m2 = re.match(r"as\s+[A-Za-z_][A-Za-z0-9_]*", text[pos:])
        if m2:
            pos += m2.end()
        paths.append(segs)
        return paths, pos


def scan_file(file: str, module: tuple[str, ...], text: str, modules: dict) -> list[Reference]:
    """Every path reference in one stripped file, with the (inline) module it is written in,
    and the inline modules it declares."""
    refs: list[Reference] = []
    stack: list[tuple[str, int]] = []  # (inline module name, brace depth inside it)
    depth = 0
    i, n = 0, len(text)
    path_start = re.compile(r"\b(crate|super|self)\s*::")
    while i < n:
        c = text[i]
        if c == "{":
            depth += 1
            i += 1
            continue
        if c == "}":
            depth -= 1
            if stack and depth < stack[-1][1]:
                stack.pop()
            i += 1
            continue
        if not (c.isalpha() or c == "_") or (i > 0 and (IDENT.match(text[i - 1]) or text[i - 1] == "$")):
            i += 1
            continue
        m = IDENT.match(text, i)
        word = m.group(0)
        current = module + tuple(s for s, _ in stack)
        if word == "mod":
            mm = re.match(r"mod\s+([A-Za-z_][A-Za-z0-9_]*)\s*([{;])", text[i:])
            if mm:
                name = mm.group(1)
                modules.setdefault(current, Module(current, file)).children.add(name)
                if mm.group(2) == "{":
                    child = current + (name,)
                    modules.setdefault(child, Module(child, file))
                    i += mm.end()
                    depth += 1
                    stack.append((name, depth))
                    continue
            i = m.end()
            continue
        if word == "use":
            before = text[max(0, i - 16) : i]
            is_pub = re.search(r"\bpub(\s*\([^)]*\))?\s*$", before) is not None
            paths, end = parse_use_tree(text, m.end(), [])
            for p in paths:
                refs.append(Reference(file, current, p, True, is_pub))
            i = end
            continue
        if path_start.match(text, i) or re.match(r"[a-z_][a-z0-9_]*\s*::\s*[A-Za-z_]", text[i : i + 80]):
            # `crate::…`, `super::…`, `self::…`, or `name::…` (a child module's path in code:
            # resolved only if `name` is a module declared here, see `absolute`).
            paths, end = parse_use_tree(text, i, [])
            for p in paths:
                refs.append(Reference(file, current, p, False, False))
            i = end
            continue
        i = m.end()
    return refs


def absolute(ref: Reference, modules: dict) -> tuple[str, ...] | None:
    """The reference's path made absolute (from `crate`), or None for another crate's path."""
    p = list(ref.path)
    base = list(ref.module)
    if p[0] == "crate":
        return tuple(p)
    if p[0] in ("super", "self"):
        while p and p[0] in ("super", "self"):
            if p[0] == "super":
                base = base[:-1]
            p = p[1:]
        return tuple(base + p)
    # 2018-edition relative paths: a child module of the current module.
    mod = modules.get(tuple(base))
    if mod and p[0] in mod.children:
        return tuple(base + p)
    return None


def resolve(path: tuple[str, ...], modules: dict, seen: frozenset = frozenset()) -> str | None:
    """The file that defines what `path` names, through re-exports."""
    k = 1
    while k < len(path) and path[:k + 1] in modules:
        k += 1
    mod = modules.get(path[:k])
    if mod is None:
        return None
    rest = path[k:]
    if rest and rest[0] in mod.reexports and (mod.path, rest[0]) not in seen:
        target = mod.reexports[rest[0]] + rest[1:]
        return resolve(target, modules, seen | {(mod.path, rest[0])})
    return mod.file


def crate_cycles(root: pathlib.Path) -> list[list[str]]:
    graph: dict[str, set[str]] = {}
    for toml in sorted(root.glob("crates/*/Cargo.toml")):
        data = tomllib.loads(toml.read_text())
        name = data["package"]["name"]
        deps: set[str] = set()
        for section in ("dependencies", "dev-dependencies", "build-dependencies"):
            for dep, spec in data.get(section, {}).items():
                deps.add(spec.get("package", dep) if isinstance(spec, dict) else dep)
        graph[name] = deps
    for name in graph:
        graph[name] &= set(graph)
    return strongly_connected(graph)


def file_graph(src_dir: pathlib.Path) -> dict[str, set[str]]:
    modules: dict[tuple[str, ...], Module] = {}
    texts: dict[str, tuple[tuple[str, ...], str]] = {}
    for f in sorted(src_dir.rglob("*.rs")):
        mpath = file_module_path(src_dir, f)
        name = str(f)
        modules.setdefault(mpath, Module(mpath, name)).file = name
        texts[name] = (mpath, strip_comments_and_strings(f.read_text()))
    refs: list[Reference] = []
    for name, (mpath, text) in texts.items():
        refs.extend(scan_file(name, mpath, text, modules))
    # Re-exports: `pub use a::B;` in module M makes `M::B` name a::B.
    for r in refs:
        if r.is_pub_use and r.path[-1] != "*":
            target = absolute(r, modules)
            if target is not None:
                modules[r.module].reexports[r.path[-1]] = target
    graph: dict[str, set[str]] = {name: set() for name in texts}
    for r in refs:
        if r.is_pub_use:
            continue  # a facade, not an import
        target = absolute(r, modules)
        if target is None:
            continue
        if target[-1] == "*":
            target = target[:-1]
        f = resolve(target, modules)
        if f is not None and f != r.file:
            graph[r.file].add(f)
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of more than one node, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main(argv: list[str]) -> int:
    root = pathlib.Path(argv[1] if len(argv) > 1 else pathlib.Path(__file__).resolve().parents[1])
    failed = False
    for comp in crate_cycles(root):
        failed = True
        print(f"crate cycle: {' <-> '.join(comp)}")
    files = 0
    for src in sorted(root.glob("crates/*/src")):
        graph = file_graph(src)
        files += len(graph)
        for comp in strongly_connected(graph):
            failed = True
            rel = [str(pathlib.Path(f).relative_to(root)) for f in comp]
            print(f"import cycle of {len(rel)} files in {src.parent.name}:")
            for f in rel:
                deps = sorted(str(pathlib.Path(d).relative_to(root)) for d in graph[str(root / f)] if d in {str(root / c) for c in rel})
                print(f"  {f} -> {', '.join(deps)}")
    if not failed:
        print(f"import_cycles: no cycle among {files} files and their crates")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

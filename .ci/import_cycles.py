#!/usr/bin/env python3
"""Import circles between sibling Rust modules.

For each crate root given (src, trainer/src, python/src), every module is a
file (`a/b.rs` or `a/b/mod.rs` is module `a::b`). A module depends on a
sibling (another child of the same parent) when it names it: `use
crate::a::c`, `super::c`, `self::c` (from mod.rs) or `crate::a::c::...`
inline, or `kitti_prep::a::c` in another crate of the workspace. A parent
may use its children and a child its parent (that is how Rust modules
share); a circle among siblings means two modules that should be one, or
a third that both need. Exits 1 and lists each circle if there is one.

Usage: import_cycles.py CRATE_SRC [CRATE_SRC ...]
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

PATH = re.compile(r"\b(crate|super|self|kitti_prep|kitti_train)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
USE_GROUP = re.compile(r"\buse\s+(crate|super|self|kitti_prep|kitti_train)((?:::[A-Za-z_][A-Za-z0-9_]*)*)::\{([^;]*)\};", re.S)
LINE_COMMENT = re.compile(r"//[^\n]*")


def module_of(root: Path, file: Path) -> tuple:
    parts = list(file.relative_to(root).with_suffix("").parts)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return tuple(parts)


def referenced(text: str, module: tuple, is_dir_module: bool) -> set:
    """Absolute module paths (tuples) that the file names."""
    text = LINE_COMMENT.sub("", text)
    found = set()

    def absolute(head: str, rest: list) -> tuple:
        if head in ("crate", "kitti_prep", "kitti_train"):
            return tuple(rest)
        # super/self: relative to the file's module (a mod.rs is its dir).
        base = list(module)
        if head == "super":
            base = base[:-1]
        while rest and rest[0] == "super":
            base = base[:-1]
            rest = rest[1:]
        return tuple(base + rest)

    for head, rest in PATH.findall(text):
        found.add(absolute(head, rest.strip(":").split("::")))
    for head, prefix, group in USE_GROUP.findall(text):
        base = prefix.strip(":").split("::") if prefix else []
        for item in re.split(r"[,{}\s]+", group):
            name = item.split("::")[0].strip()
            if name and name[0].isalpha() and name not in ("self",):
                found.add(absolute(head, base + [name]))
    return found


def cycles(root: Path) -> list:
    files = sorted(root.rglob("*.rs"))
    modules = {module_of(root, f): f for f in files}
    edges = {m: set() for m in modules}
    for m, f in modules.items():
        text = f.read_text(encoding="utf-8")
        for path in referenced(text, m, f.name == "mod.rs"):
            # The deepest known module the path names.
            target = None
            for k in range(len(path), 0, -1):
                if path[:k] in modules:
                    target = path[:k]
                    break
            if target is None or target == m:
                continue
            # Siblings only: the same parent, neither inside the other.
            common = 0
            while common < min(len(m), len(target)) and m[common] == target[common]:
                common += 1
            if common == len(m) or common == len(target):
                continue
            a, b = m[: common + 1], target[: common + 1]
            if a != b:
                edges.setdefault(a, set()).add(b)
    # Tarjan's strongly connected components.
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
                out.append(sorted("::".join(c) for c in comp))

    sys.setrecursionlimit(10000)
    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def main() -> int:
    bad = 0
    for arg in sys.argv[1:]:
        for comp in cycles(Path(arg)):
            print(f"{arg}: import circle among {', '.join(comp)}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""The package layout, derived from the imports: which project package imports which.

Every ``import`` and ``from ... import`` of every module of the project's packages is read
with :mod:`ast` (module level and inside functions alike, since a lazy import is a
dependency too). The result is the package graph, checked against the layers (a package
imports only packages of lower layers; packages of one layer never import each other), and
written as ``docs/layout.md``: a mermaid diagram and a table of each package's project and
third-party imports (package names only, so that the file changes when the layering does,
not with every new import of a module).

    python -m tools.layout            # print docs/layout.md
    python -m tools.layout --write    # write it
    python -m tools.layout --check    # exit 1 if the committed file differs or a layer is broken
"""
from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["LAYERS", "PACKAGES", "Layout", "scan", "violations", "render", "main"]

#: bottom first; a package may import packages of lower layers only
LAYERS: tuple[tuple[str, ...], ...] = (
    ("gs_core",),
    ("mavwire",),
    ("mavbridge", "sim"),
    ("tools",),
)
PACKAGES = tuple(p for layer in LAYERS for p in layer)
ROOT = Path(__file__).resolve().parents[1]
DOC = Path("docs") / "layout.md"


@dataclass
class Layout:
    """``deps[a][b]``: the modules of package ``b`` that package ``a`` imports;
    ``third_party[a]``: the top-level names of the other distributions ``a`` imports."""

    deps: dict[str, dict[str, set[str]]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(set)))
    third_party: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported(tree: ast.AST, module: str, is_package: bool):
    """Absolute names of everything a module imports (``from a import b`` yields ``a.b``:
    ``b`` may be a module)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for a in node.names:
                yield f"{prefix}.{a.name}" if a.name != "*" else prefix


def scan(root: Path = ROOT) -> Layout:
    """Read every module of :data:`PACKAGES` under ``root``."""
    out = Layout()
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            module = _module_name(path, root)
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for name in _imported(tree, module, path.name == "__init__.py"):
                top = name.split(".")[0]
                if top == pkg or top in stdlib:
                    continue
                if top in PACKAGES:
                    out.deps[pkg][top].add(_existing_module(root, name))
                else:
                    out.third_party[pkg].add(top)
    return out


def _existing_module(root: Path, name: str) -> str:
    """The longest prefix of ``name`` that is a module or package file under ``root``
    (``mavwire.frames.wrap_pi`` -> ``mavwire.frames``)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        p = root.joinpath(*parts[:n])
        if p.with_suffix(".py").is_file() or (p / "__init__.py").is_file():
            return ".".join(parts[:n])
    return parts[0]


def _layer(pkg: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if pkg in layer)


def violations(layout: Layout) -> list[str]:
    """Every import of a package of the same or a higher layer, as ``"a -> b (modules)"``."""
    bad = []
    for a in sorted(layout.deps):
        for b in sorted(layout.deps[a]):
            if _layer(b) >= _layer(a):
                bad.append(f"{a} -> {b} ({', '.join(sorted(layout.deps[a][b]))})")
    return bad


def render(layout: Layout) -> str:
    """``docs/layout.md``: deterministic (sorted), no paths, no dates."""
    lines = [
        "# Package layout",
        "",
        "Generated from the imports by `python -m tools.layout --write` (every `import` of every",
        "module, lazy ones included); `tests/tools/test_layout.py` checks that this file is what",
        "the tool writes and that no package imports one of its own or a higher layer.",
        "",
        "Layers, bottom first: " + "; ".join(", ".join(f"`{p}`" for p in layer) for layer in LAYERS)
        + ". An arrow points from a package to one it imports.",
        "",
        "```mermaid",
        "graph TD",
    ]
    for i, layer in reversed(list(enumerate(LAYERS))):   # top layer first, as drawn
        lines.append(f"  subgraph L{i}[layer {i}]")
        lines.extend(f"    {p}" for p in layer)
        lines.append("  end")
    for a in PACKAGES:
        for b in PACKAGES:
            if b in layout.deps.get(a, {}):
                lines.append(f"  {a} --> {b}")
    lines += ["```", "", "| package | layer | imports from the project | third-party imports |",
              "|---|---|---|---|"]
    for a in PACKAGES:
        deps = layout.deps.get(a, {})
        proj = ", ".join(f"`{b}`" for b in PACKAGES if b in deps) or "none"
        third = ", ".join(f"`{t}`" for t in sorted(layout.third_party.get(a, ()))) or "none"
        lines.append(f"| `{a}` | {_layer(a)} | {proj} | {third} |")
    bad = violations(layout)
    lines += ["", "Layer violations: " + ("; ".join(bad) if bad else "none") + ".", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.layout", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help=f"write {DOC}")
    g.add_argument("--check", action="store_true", help=f"exit 1 if {DOC} is stale or a layer is broken")
    args = p.parse_args(argv)
    layout = scan()
    text = render(layout)
    path = ROOT / DOC
    if args.write:
        path.write_text(text, encoding="utf-8")
        return 0
    if args.check:
        stale = not path.is_file() or path.read_text(encoding="utf-8") != text
        bad = violations(layout)
        for b in bad:
            print(f"layer violation: {b}", file=sys.stderr)
        if stale:
            print(f"{DOC} is stale: run python -m tools.layout --write", file=sys.stderr)
        return 1 if stale or bad else 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

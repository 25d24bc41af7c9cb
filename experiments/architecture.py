"""The blocks of the code and their imports, read from the code (``experiments.architecture``).

Every module of ``flexjax/``, ``tuning/`` and ``experiments/`` is parsed (``ast``, nothing is
imported) and put in its block: a subpackage of ``flexjax`` (``_plant``, ``_control``, ...),
``flexjax`` itself (its ``__init__``: the public face), ``tuning``, or a folder of
``experiments``. An arrow A -> B says a module of A imports one of B. Floors: a block stands
one floor above the highest block it imports (floor 1 imports no other block).

Writes the picture between the markers of ``docs/architecture.md`` (a Mermaid graph, drawn by
GitHub) and ``docs/figures/architecture.png``; ``--check`` only compares and exits 1 when
the document is not what the code gives (the test suite runs it).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("flexjax", "tuning", "experiments")
DOC = ROOT / "docs" / "architecture.md"
FIGURE = ROOT / "docs" / "figures" / "architecture.png"
BEGIN, END = "<!-- architecture:begin -->", "<!-- architecture:end -->"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def block_of(module: str) -> str:
    """The block a module belongs to: ``flexjax._plant``, ``flexjax``, ``tuning``,
    ``experiments.bench``, ``experiments`` ..."""
    parts = module.split(".")
    if parts[0] == "flexjax":
        return "flexjax" if len(parts) == 1 else f"flexjax.{parts[1]}"
    if parts[0] == "experiments" and len(parts) > 2:
        return f"experiments.{parts[1]}"
    if parts[0] == "experiments" and len(parts) == 2 and (ROOT / "experiments" / parts[1]).is_dir():
        return f"experiments.{parts[1]}"
    return parts[0]


def imports_of(path: Path) -> set[str]:
    """The project modules ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            names = [stem] + [f"{stem}.{a.name}" for a in node.names]
        else:
            continue
        out.update(n for n in names if n.split(".")[0] in PACKAGES)
    return out


def graph() -> dict:
    """``modules`` {name: path}, ``module_edges`` and ``edges`` (block to block) as sets of
    (importer, imported), ``lines`` per block and the sorted ``blocks``."""
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            modules[module_name(path)] = path
    edges = set()
    lines = defaultdict(int)
    module_edges = set()
    for module, path in modules.items():
        src = block_of(module)
        lines[src] += len(path.read_text().splitlines())
        imported = {m for m in imports_of(path) if m in modules and m != module}
        module_edges.update((module, m) for m in imported)
        edges.update((src, dst) for dst in {block_of(m) for m in imported} - {src})
    blocks = sorted(lines)
    return {
        "modules": modules,
        "module_edges": module_edges,
        "edges": edges,
        "lines": dict(lines),
        "blocks": blocks,
    }


def floors(blocks, edges) -> dict:
    """Floor of each block (1 + the highest floor it imports); ValueError on a circle."""
    below = defaultdict(set)
    for src, dst in edges:
        below[src].add(dst)
    floor, visiting = {}, set()

    def visit(b):
        if b in floor:
            return floor[b]
        if b in visiting:
            raise ValueError(f"import circle through block {b}")
        visiting.add(b)
        floor[b] = 1 + max((visit(d) for d in below[b]), default=0)
        visiting.discard(b)
        return floor[b]

    for b in blocks:
        visit(b)
    return floor


def _node(block: str) -> str:
    return block.replace(".", "_")


def mermaid(g: dict) -> str:
    """The picture as a Mermaid graph: one row per floor, the ground floor at the bottom."""
    level = floors(g["blocks"], g["edges"])
    rows = ["```mermaid", "graph BT"]
    for f in sorted(set(level.values())):
        rows.append(f"  subgraph floor{f}[floor {f}]")
        for b in sorted(x for x in g["blocks"] if level[x] == f):
            rows.append(f'    {_node(b)}["{b}"]')
        rows.append("  end")
    for src, dst in sorted(g["edges"]):
        rows.append(f"  {_node(src)} --> {_node(dst)}")
    rows.append("```")
    return "\n".join(rows)


def draw(g: dict, path: Path) -> None:
    """The same picture as a PNG: blocks on their floors, arrows to what they import."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    level = floors(g["blocks"], g["edges"])
    by_floor = defaultdict(list)
    for b in g["blocks"]:
        by_floor[level[b]].append(b)
    pos = {}
    for f, members in by_floor.items():
        members.sort()
        stagger = 0.1 * (-1) ** f if len(members) == 1 else 0.0  # arrows do not pass boxes
        for i, b in enumerate(members):
            pos[b] = ((i + 1) / (len(members) + 1) + stagger, f)
    fig, ax = plt.subplots(figsize=(10, 0.85 * max(by_floor) + 1))
    for src, dst in g["edges"]:
        (x0, y0), (x1, y1) = pos[src], pos[dst]
        ax.annotate("", xy=(x1, y1 + 0.18), xytext=(x0, y0 - 0.18),
                    arrowprops=dict(arrowstyle="->", color="0.55", lw=0.8,
                                    connectionstyle="arc3,rad=0.12"))  # fmt: skip
    for b, (x, y) in pos.items():
        face = "#dbe9f6" if b.startswith("flexjax") else "#f6e7d8"
        ax.text(x, y, f"{b}\n{g['lines'][b]} lines", ha="center", va="center", fontsize=8,
                bbox=dict(boxstyle="round", fc=face, ec="0.4"))  # fmt: skip
    ax.set_xlim(0, 1)
    ax.set_ylim(0.4, max(by_floor) + 0.6)
    ax.set_yticks(sorted(by_floor), [f"floor {f}" for f in sorted(by_floor)])
    ax.set_xticks([])
    for side in ("top", "right", "bottom"):
        ax.spines[side].set_visible(False)
    ax.set_title("flexjax: blocks and their imports (an arrow points to what a block imports)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def section(g: dict) -> str:
    return f"{BEGIN}\n{mermaid(g)}\n{END}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare only; exit 1 on a change")
    args = parser.parse_args(argv)
    g = graph()
    text = DOC.read_text()
    if BEGIN not in text or END not in text:
        print(f"{DOC}: the markers {BEGIN} / {END} are missing", file=sys.stderr)
        return 1
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + section(g) + tail
    if args.check:
        if new != text:
            print(f"{DOC} is not what the code gives: run python -m experiments.architecture")
            return 1
        return 0
    DOC.write_text(new)
    draw(g, FIGURE)
    print(f"wrote {DOC} and {FIGURE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

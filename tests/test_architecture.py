"""The house as docs/architecture.md draws it: blocks without circles, arrows pointing down,
small modules, and the picture made from today's code."""

import pytest

from experiments import architecture as arch


@pytest.fixture(scope="module")
def graph():
    return arch.graph()


def test_the_documented_picture_is_what_the_code_gives():
    assert arch.main(["--check"]) == 0


def test_no_circle_between_blocks_or_modules(graph):
    arch.floors(graph["blocks"], graph["edges"])  # ValueError on a circle
    # a package's __init__ hands its modules' names on: the arrows between an __init__ and
    # its own modules are the package importing itself, not a circle of two blocks
    modules = set(graph["modules"])
    edges = {
        (a, b)
        for a, b in graph["module_edges"]
        if not (b.startswith(a + ".") or a.startswith(b + "."))
    }
    arch.floors(sorted(modules), edges)


def test_arrows_point_down(graph):
    """flexjax imports neither tuning nor experiments; tuning imports flexjax's public face
    only (never a private module) and not experiments."""
    for src, dst in graph["edges"]:
        if src.startswith("flexjax"):
            assert dst.startswith("flexjax"), (src, dst)
        if src == "tuning":
            assert dst == "flexjax", (src, dst)
    for module, path in graph["modules"].items():
        if module.startswith("tuning"):
            private = {m for m in arch.imports_of(path) if m.startswith("flexjax._")}
            assert not private, (module, private)


def test_no_module_over_500_lines(graph):
    paths = list(graph["modules"].values()) + sorted((arch.ROOT / "tests").glob("*.py"))
    long = {str(p.relative_to(arch.ROOT)): n for p in paths
            if (n := len(p.read_text().splitlines())) > 500}  # fmt: skip
    assert not long, long

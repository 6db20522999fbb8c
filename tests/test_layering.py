"""Data flows one way: what the graph and the comparison methods share lives below both, so the
product (the graph) never depends on its comparison methods."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "wmigraph"


def imported_modules(path: Path, package: Path = PACKAGE) -> set[str]:
    """Every module a file of ``package`` imports, at the top or inside a function (relative
    imports resolved)."""
    parts = path.relative_to(package.parent).with_suffix("").parts
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(parts[: len(parts) - node.level]) + "." if node.level else ""
            module = base + (node.module or "")
            out.add(module)
            out.update(f"{module}.{a.name}" for a in node.names)
    return out


def test_the_graph_imports_nothing_from_the_baselines():
    offenders = {
        str(p.relative_to(PACKAGE)): sorted(m for m in imported_modules(p) if m.startswith("wmigraph.baselines"))
        for p in sorted((PACKAGE / "graph").glob("*.py"))
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"wmigraph/graph imports the comparison methods: {offenders}"


def test_the_check_sees_an_import_inside_a_function(tmp_path):
    # The checker itself: a lazy import of a baseline inside a function counts.
    f = tmp_path / "wmigraph" / "graph" / "probe.py"
    f.parent.mkdir(parents=True)
    f.write_text(
        "def f():\n    from wmigraph.baselines.odometry import wheel_odometry\n    from ..baselines import wmin\n"
    )
    found = imported_modules(f, tmp_path / "wmigraph")
    assert "wmigraph.baselines.odometry" in found and "wmigraph.baselines.wmin" in found

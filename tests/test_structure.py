"""The package's structure: no import cycle among pincal's modules (function-level imports
counted), no module importing another's private name, no test or doc naming what a clone lacks."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "pincal"


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(name: str, path: Path, modules: dict):
    """(imported module, imported names) of every import statement, at any depth."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "pincal":
                    yield a.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "pincal":
                continue
            names = [a.name for a in node.names]
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in modules]
            yield from ((s, []) for s in subs)
            rest = [n for n in names if f"{target}.{n}" not in modules]
            if rest or not subs:
                yield target, rest


def _graph():
    modules = _modules()
    graph, private = {}, []
    for name, path in modules.items():
        edges = set()
        for target, names in _imports(name, path, modules):
            assert target in modules, f"{name} imports {target}, which is not a module"
            edges.add(target)
            private += [(name, target, n) for n in names if n.startswith("_")
                        and n != "__version__"]
        graph[name] = edges - {name}
    return graph, private


def test_no_import_cycle():
    graph, _ = _graph()
    assert len(graph) > 20  # the package was found
    state: dict = {}
    stack: list = []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                cycle = stack[stack.index(n):] + [n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_cycle_check_finds_a_cycle(tmp_path, monkeypatch):
    """The checker itself: a planted cycle (a -> b -> a, one import inside a function) fails."""
    pkg = tmp_path / "pincal"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from .a import g\n")
    for i in range(20):
        (pkg / f"m{i}.py").write_text("")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    monkeypatch.setattr(__import__(__name__), "PKG", pkg)
    try:
        test_no_import_cycle()
    except AssertionError as exc:
        assert "pincal.a -> pincal.b -> pincal.a" in str(exc)
    else:
        raise AssertionError("the planted cycle was not found")


def test_no_private_names_across_modules():
    _, private = _graph()
    assert not private, private


def test_nothing_names_what_a_clone_lacks():
    """The repository stands on its own: no path into the steering repository's shared folder,
    no 'issue N' in the package, docs or tests."""
    import re

    shared = "../" + "shared"  # spelled apart, so that this file does not name it either
    bad = []
    for folder in ("pincal", "docs", "tests", "benchmarks", "notebooks", "robots"):
        for p in (ROOT / folder).rglob("*"):
            if p.suffix not in (".py", ".md", ".ipynb", ".yaml", ".urdf") or p == Path(__file__):
                continue
            text = p.read_text(errors="replace")
            if shared in text or re.search(r"\bissues? \d", text):
                bad.append(str(p.relative_to(ROOT)))
    readme = (ROOT / "README.md").read_text()
    assert shared not in readme
    assert not bad, bad


STAGES = (
    ("pincal.errors", "pincal.options", "pincal.board", "pincal.version", "pincal.cores"),
    ("pincal.model",),
    ("pincal.vision",),
    ("pincal.inputs",),
    ("pincal.body",),
    ("pincal.observe",),
    ("pincal.identify",),
    ("pincal.outputs",),
    ("pincal.plan",),
    ("pincal.simulate",),
    ("pincal.pipeline", "pincal.commands"),
    ("pincal.cli", "pincal.__main__", "pincal"),
)
"""The floors, lowest first: a module imports from its own floor or from those below it (the
model never sees a capture folder, observing knows nothing of identifying, only the outputs
write what a fit hands over, and only the command line sits above the pipeline)."""


def _floor(module: str) -> int:
    for i, names in enumerate(STAGES):
        if any(module == n or module.startswith(n + ".") for n in names if n != "pincal"):
            return i
    assert module == "pincal", f"{module} is on no floor of STAGES"
    return len(STAGES) - 1


def test_no_stage_imports_a_later_one():
    graph, _ = _graph()
    up = sorted(f"{m} -> {n}" for m, targets in graph.items() for n in targets
                if _floor(n) > _floor(m))
    assert not up, up


def test_the_top_level_holds_the_entry_points_and_the_stages():
    top = sorted(p.stem for p in PKG.glob("*.py"))
    assert len(top) <= 9, top
    stages = {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()}
    assert stages == {"inputs", "observe", "model", "identify", "outputs", "body", "plan",
                      "simulate", "vision", "commands"}, stages


def test_the_repository_top_level_is_the_agreed_one():
    """What git tracks at the repository's top level: the package, its folders and the files
    a project keeps there (a log of a local run had been committed beside them)."""
    import subprocess

    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    top = {line.split("/", 1)[0] for line in out.splitlines() if line}
    assert top <= {".ci", ".gitignore", "LICENSE", "NOTICE", "README.md", "pyproject.toml",
                   "pincal", "robots", "tests", "notebooks", "docs", "benchmarks"}, top

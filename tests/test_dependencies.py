"""What the code imports is what pyproject.toml declares, and the reverse.

A fresh virtual environment installs only what pyproject.toml names, so an import of a package
that is installed here by hand but not declared passes on this machine and fails on a user's. The
tests read every module's imports (at any depth, function-level ones too) with ``ast``:

* every third-party module that pincal imports belongs to a distribution in ``dependencies``
  (or is shipped by one of them, as coal is by pin: checked against that distribution's own
  requirements where it is installed);
* every module the tests import belongs to ``dependencies`` or the ``dev`` extra;
* every declared distribution is imported somewhere, or is named in :data:`USED_WITHOUT_IMPORT`
  with the file that uses it some other way (and that file must still name it).
"""

from __future__ import annotations

import ast
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parent.parent

DISTRIBUTION = {"cv2": "opencv-python-headless", "yaml": "pyyaml", "pinocchio": "pin"}
"""Import name -> distribution, where the two differ (else the same name, '_' read as '-')."""

SHIPPED_BY = {"coal": "pin", "xacro": "xacrodoc"}
"""Modules that a declared distribution brings with it (a requirement of its own)."""

USED_WITHOUT_IMPORT = {
    "example-robot-data": ("pincal/inputs/robots.py", 'distribution("example-robot-data")'),
    "plotly": ("pincal/outputs/report/plotly_page.py", 'find_spec("plotly")'),
    "ruff": (".ci/run", "/bin/ruff\" check"),
    "ipykernel": ("tests/test_notebooks.py", "kernel_name"),
    "pytest-xdist": ("pyproject.toml", "-n 2 --dist loadgroup"),
}
"""Declared distributions that no module imports: (the file that uses it, what it says there).
example-robot-data ships robot descriptions as files, found through its metadata; plotly's
JavaScript is read from its package folder; ruff is the linter CI runs; ipykernel is the
kernel the notebooks run on; pytest-xdist runs the tests on two workers (pyproject.toml's
addopts)."""

FIRST_PARTY = {"pincal", "conftest", "benchmarking"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(req: str) -> str:
    return _norm(re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req).group(1))


def _declared(pyproject: str | None = None) -> tuple[set, set]:
    """(dependencies, the dev extra) of pyproject.toml (or of the text given), normalised."""
    text = (ROOT / "pyproject.toml").read_text() if pyproject is None else pyproject
    project = tomllib.loads(text)["project"]
    deps = {_requirement_name(r) for r in project["dependencies"]}
    dev = {_requirement_name(r) for r in project["optional-dependencies"]["dev"]}
    return deps, dev


def _third_party_imports(files) -> dict:
    """{top-level module: first file importing it} over absolute imports that are neither the
    standard library nor this repository's own."""
    found: dict = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                top = n.split(".")[0]
                if top in sys.stdlib_module_names or top in FIRST_PARTY or top == "__future__":
                    continue
                if path.parent.name == "tests" and (ROOT / "tests" / f"{top}.py").exists():
                    continue  # a test module importing another test module
                found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def _distribution(module: str) -> str:
    return _norm(DISTRIBUTION.get(module, module))


def _package_files():
    return sorted((ROOT / "pincal").rglob("*.py"))


def _missing(imports: dict, allowed: set) -> list:
    out = []
    for mod, where in sorted(imports.items()):
        if mod in SHIPPED_BY and _norm(SHIPPED_BY[mod]) in allowed:
            continue
        if _distribution(mod) not in allowed:
            out.append(f"{where} imports {mod} (distribution {_distribution(mod)}), "
                       "which pyproject.toml does not declare")
    return out


def test_every_third_party_import_of_pincal_is_declared():
    deps, _ = _declared()
    imports = _third_party_imports(_package_files())
    assert len(imports) >= 10  # numpy, scipy, cv2, pinocchio, ...: the imports were read
    assert not _missing(imports, deps), _missing(imports, deps)


def test_every_import_of_the_tests_is_declared_for_them():
    deps, dev = _declared()
    imports = _third_party_imports(sorted((ROOT / "tests").glob("*.py")))
    assert "pytest" in imports
    assert not _missing(imports, deps | dev), _missing(imports, deps | dev)


def test_every_declared_distribution_is_used():
    deps, dev = _declared()
    used = {_distribution(m) for m in _third_party_imports(
        _package_files() + sorted((ROOT / "tests").glob("*.py")))}
    unused = []
    for dist in sorted(deps | dev):
        if dist in used:
            continue
        if dist in USED_WITHOUT_IMPORT:
            where, says = USED_WITHOUT_IMPORT[dist]
            if says in (ROOT / where).read_text():
                continue
            unused.append(f"{dist}: {where} no longer says {says!r}")
        else:
            unused.append(f"{dist} is declared and never imported")
    assert not unused, unused


def test_a_shipped_module_comes_with_its_distribution():
    """coal is imported as pin's, xacro as xacrodoc's: each must be a requirement of the
    distribution that brings it (where that is installed)."""
    for mod, dist in SHIPPED_BY.items():
        try:
            reqs = metadata.requires(dist) or []
        except metadata.PackageNotFoundError:
            pytest.skip(f"{dist} is not installed")
        assert mod in {_requirement_name(r) for r in reqs}, (mod, dist, reqs)


def test_the_import_names_resolve_to_their_distributions():
    """The table's mapping is the installed packages' own: the module's file is one of the
    distribution's files."""
    import importlib.util

    for mod, dist in DISTRIBUTION.items():
        spec = importlib.util.find_spec(mod)
        assert spec is not None and spec.origin, mod
        files = {Path(metadata.distribution(dist).locate_file(f)).resolve()
                 for f in metadata.distribution(dist).files or ()}
        assert Path(spec.origin).resolve() in files, (mod, dist)


def test_an_undeclared_import_is_found():
    """The checker itself: yourdfpy left out of pyproject.toml is named, with the module that
    imports it."""
    text = (ROOT / "pyproject.toml").read_text()
    cut = re.sub(r'\s*"yourdfpy[^"]*",', "", text)
    assert cut != text
    deps, _ = _declared(cut)
    missing = _missing(_third_party_imports(_package_files()), deps)
    assert missing == ["pincal/body/meshes.py imports yourdfpy (distribution yourdfpy), which "
                       "pyproject.toml does not declare"], missing

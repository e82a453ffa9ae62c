"""The package as shipped: one version, its metadata, licence, citation, changelog and wheel contents.

.ci/run also builds the wheel, installs it in a fresh virtual environment and runs
``granular run --quick`` from it; these tests are the fast part of that contract.
"""
import ast
import importlib.metadata
import re
from pathlib import Path

import pytest
import setuptools

import granular

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]
PAPER_DOI = "10.1103/PhysRevE.65.051304"  # Lutsko, Brey & Dufty, Phys. Rev. E 65, 051304 (2002)
# PEP 440 public version (release, optional pre/post/dev segments)
PEP440 = re.compile(r"^\d+(\.\d+)*((a|b|rc)\d+)?(\.post\d+)?(\.dev\d+)?$")


def test_version_is_written_once_in_granular_init():
    assert "version" not in PROJECT and "version" in PROJECT["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "granular.__version__"}
    # setuptools reads the attribute without importing granular (which needs NumPy) only from a
    # plain string literal assigned at module level: check that it is one, and that it is the one.
    tree = ast.parse((ROOT / "granular" / "__init__.py").read_text())
    literals = [node.value.value for node in tree.body
                if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__version__" for t in node.targets)
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)]
    assert literals == [granular.__version__]
    assert PEP440.match(granular.__version__), granular.__version__


def test_installed_metadata_version_is_granular_version():
    try:
        installed = importlib.metadata.version("granular")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("granular is not installed (pip install -e '.[test]')")
    assert installed == granular.__version__


def test_dependencies_and_extras():
    deps = PROJECT["dependencies"]
    names = {re.split(r"[\s<>=!;\[]", d, maxsplit=1)[0].lower() for d in deps}
    assert {"numpy", "numba", "jax", "jaxlib", "optax", "h5py", "typer", "dask"} <= names
    # the sweep configuration is read with tomllib, which Python has only from 3.11 on
    assert PROJECT["requires-python"] == ">=3.10"
    assert any(d.startswith("tomli") and "python_version < '3.11'" in d for d in deps), deps
    extras = PROJECT["optional-dependencies"]
    assert any(d.startswith("jax[cuda12]") for d in extras["cuda"]), extras["cuda"]
    assert {re.split(r"[<>=]", d)[0] for d in extras["lint"]} >= {"ruff", "import-linter"}
    assert "pytest>=8" in extras["test"]
    assert PROJECT["scripts"]["granular"] == "granular.cli:command"


def test_wheel_ships_every_package_of_granular_and_analysis_and_nothing_else():
    include = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
    found = set(setuptools.find_packages(where=str(ROOT), include=include))
    assert {"granular", "granular.engine", "analysis"} <= found
    assert all(p.split(".")[0] in ("granular", "analysis") for p in found), found
    # every folder of the two packages that holds Python code must be a package, or the wheel drops it
    on_disk = {".".join(d.relative_to(ROOT).parts) for top in ("granular", "analysis")
               for d in [ROOT / top, *(ROOT / top).rglob("*")]
               if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))}
    assert on_disk == found


def test_license_is_mit_and_shipped():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the granular developers" in text
    assert "THE SOFTWARE IS PROVIDED \"AS IS\"" in text
    assert PROJECT["license"] == "MIT" and PROJECT["license-files"] == ["LICENSE"]


def test_citation_cites_the_software_and_the_paper():
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == granular.__version__
    assert cff["license"] == PROJECT["license"]
    assert cff["authors"] and cff["title"]
    paper = [r for r in cff.get("references", []) if r.get("doi") == PAPER_DOI]
    assert len(paper) == 1, cff.get("references")
    paper = paper[0]
    assert [a["family-names"] for a in paper["authors"]] == ["Lutsko", "Brey", "Dufty"]
    assert (paper["journal"], paper["volume"], paper["start"], paper["year"]) == (
        "Physical Review E", 65, "051304", 2002)


def test_changelog_has_this_version_and_an_unreleased_section():
    text = (ROOT / "CHANGELOG.md").read_text()
    headings = re.findall(r"^## \[([^\]]+)\]", text, flags=re.M)
    assert headings[0] == "Unreleased"
    assert granular.__version__ in headings
    # Keep a Changelog: each release heading carries an ISO date
    assert re.search(rf"^## \[{re.escape(granular.__version__)}\] - \d{{4}}-\d{{2}}-\d{{2}}$", text, flags=re.M)


def test_ci_runs_the_readme_commands_then_lint_and_the_wheel():
    ci = (ROOT / ".ci" / "run").read_text()
    readme = (ROOT / "README.md").read_text()
    # the README promises that CI runs exactly its test command, in a fresh venv with the test extra
    assert "python -m pytest -q" in readme and "pip install -e \".[test]\"" in readme
    steps = ["python3 -m venv .venv-ci", 'pip install --quiet -e ".[test,lint]"', "\npython -m pytest -q 2>&1",
             "ruff check .", "lint-imports", "python -m build", "granular run --quick", "granular info"]
    where = [ci.find(step) for step in steps]
    assert -1 not in where, [s for s, i in zip(steps, where, strict=True) if i < 0]
    assert where == sorted(where), "CI must install, test, lint, then ship, in that order"
    assert "5) " in ci and "set -euo pipefail" in ci  # pytest's 'no tests collected' fails CI

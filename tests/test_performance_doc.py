"""docs/performance.md is a reference: its commands exist, its cited sections exist, it has no dates."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "performance.md"
#: The reference stays short enough to read; the history lives in CHANGELOG.md.
MAX_LINES = 300


def _doc_text() -> str:
    return DOC.read_text()


def _benchmark_commands(text: str) -> list[tuple[str, list[str]]]:
    """Every ``python benchmarks/NAME.py ARGS`` inside backticks: (script name, its --flags)."""
    commands = []
    for code in re.findall(r"`([^`]+)`", text):
        m = re.match(r"(?:taskset -c \d+ )?python benchmarks/(\w+)\.py(.*)", code)
        if m:
            commands.append((m.group(1), re.findall(r"(--[a-z][a-z-]*)", m.group(2))))
    return commands


def test_reference_is_short_and_undated():
    text = _doc_text()
    assert len(text.splitlines()) < MAX_LINES
    assert not re.search(r"\b\d{4}-\d{2}-\d{2}\b", text), "dated measurements belong in CHANGELOG.md"
    assert "Performance history" in text  # where the history went
    assert "## Performance history" in (ROOT / "CHANGELOG.md").read_text()


def test_every_benchmark_command_names_a_script_and_its_flags():
    commands = _benchmark_commands(_doc_text())
    assert len({name for name, _ in commands}) >= 10, commands  # the table's commands were found
    for name, flags in commands:
        script = ROOT / "benchmarks" / f"{name}.py"
        assert script.is_file(), f"docs/performance.md runs benchmarks/{name}.py, which does not exist"
        source = script.read_text()
        for flag in flags:
            assert f'"{flag}"' in source, f"benchmarks/{name}.py has no option {flag}"


def test_sections_cited_elsewhere_exist():
    text = _doc_text()
    titles = [t.strip().lower() for t in re.findall(r"^#+ (.+)$", text, flags=re.M)]
    titles += [t.strip().lower() for t in re.findall(r"\*{1,2}(\w[^*\n]*)\*{1,2}", text)]  # bold, italic labels
    cited = []
    sources = [p for d in ("granular", "analysis", "benchmarks", "docs", "tests")
               for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".md")]
    for path in [*sources, ROOT / "README.md", ROOT / "pyproject.toml"]:
        joined = re.sub(r"\n\s*(?:#:?\s*)?", " ", path.read_text())  # citations wrap across comment lines
        for m in re.finditer(r'performance\.md,\s*"([^"]+)"', joined):
            cited.append((path.relative_to(ROOT), " ".join(m.group(1).split()).lower()))
    assert cited  # the code does cite sections by name
    missing = [(str(p), t) for p, t in cited if not any(h.startswith(t) for h in titles)]
    assert not missing, f"sections cited but not in docs/performance.md: {missing}"

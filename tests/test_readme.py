"""Every code block of the README's Python API tour runs (with fewer collisions) and gives a
sensible D/D_E, so the tour cannot drift from the API again."""
import importlib
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _tour_blocks():
    text = README.read_text()
    start = text.index("## Python API")
    end = text.index("\n## ", start + 1)
    return re.findall(r"```python\n(.*?)```", text[start:end], re.S)


def _shorter(code):
    return code.replace("500_000", "100_000").replace("200_000", "20_000")


def test_tour_has_the_engine_and_the_report_blocks():
    blocks = _tour_blocks()
    assert len(blocks) == 2
    assert "Engine(p)" in blocks[0] and "report.results(" in blocks[1]
    # every name the tour's text gives as granular.X.Y(...) exists
    text = README.read_text()
    section = text[text.index("## Python API"):]
    section = section[:section.index("\n## ", 1)]
    for module, name in re.findall(r"`(granular(?:\.\w+)*)\.(\w+)\(", section):
        assert hasattr(importlib.import_module(module), name), f"{module}.{name}"


def test_engine_block_runs(capsys):
    exec(compile(_shorter(_tour_blocks()[0]), "README.md", "exec"), {})
    d, err, ratio = (float(x) for x in capsys.readouterr().out.split())
    assert d > 0 and 0 < err < d
    assert 0.8 < ratio < 1.5  # n* = 0.25, alpha = 0.8: the paper's Fig. 5 has D/D_E ~ 1.1


def test_report_block_runs(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(_shorter(_tour_blocks()[1]), "README.md", "exec"), {})
    ratio, err, n_warnings = (float(x) for x in capsys.readouterr().out.split())
    assert (tmp_path / "tour.h5").exists()
    assert 0.8 < ratio < 1.5 and 0 < err < 0.2 * ratio
    assert n_warnings <= 1  # shortened to 1e5 collisions, the tour has ~5 blocks: the preflight says so

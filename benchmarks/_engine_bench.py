"""``benchmarks/engine.py`` as a module, for the benchmarks built on it.

Run as a script, a benchmark's own folder comes first on ``sys.path``, and ``benchmarks/analysis.py``
would then shadow the ``analysis`` package. Importing this module (which the script's folder still
finds) puts the repository root there instead and loads ``engine.py`` under the name
``engine_benchmark``; ``bench`` is that module, ``ROOT`` the repository root.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_here = str(ROOT / "benchmarks")
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, str(ROOT))
_spec = importlib.util.spec_from_file_location("engine_benchmark", ROOT / "benchmarks" / "engine.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

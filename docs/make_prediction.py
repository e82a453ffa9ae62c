"""D predicted without a fit against the stored MD: the goal metrics and the table of docs/results.md.

    python docs/make_prediction.py            # rewrites the "D predicted without a fit" block of docs/results.md

The MD D/D_E (Green–Kubo, with its error) is read from the table "D_MD/D_E for every state point"
of docs/results.md (the paper sweep, N = 108 and 500); the predictions are
analysis.prediction.diffusion_ratio_predicted (no fitted parameter, no MD input). The
last columns take the elastic part K from the α = 1, N = 108 MD of the same n* (labelled:
that is not a prediction of K, it tests the α and N dependence of Eq. P1 alone).
"""
import os
import re
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import granular  # noqa: E402,F401  (configures JAX: float64)
from granular.results_beyond import END as SECTION_END  # noqa: E402
from granular.results_beyond import PREDICTION_BEGIN as BEGIN  # noqa: E402
from granular.results_beyond import PREDICTION_END as END  # noqa: E402
from granular.results_beyond import prediction_rows, prediction_section  # noqa: E402


def md_points(text):
    """(N, n*, α, D/D_E, error) of every row of the "D_MD/D_E for every state point" table."""
    start = text.index("## D_MD/D_E for every state point")
    stop = text.index("\n## ", start + 10)
    out = []
    for line in text[start:stop].splitlines():
        m = re.match(r"\| (\d+) \| ([\d.]+) \| ([\d.]+) \|.*\*\*([\d.]+) ± ([\d.]+)\*\*", line)
        if m:
            out.append((int(m[1]), float(m[2]), float(m[3]), float(m[4]), float(m[5])))
    return out


def main(results_md=ROOT / "docs" / "results.md") -> None:
    """Compute the rows and write the block between BEGIN and END (inserted before the Beyond end marker)."""
    text = Path(results_md).read_text()
    block = BEGIN + "\n" + prediction_section(prediction_rows(md_points(text))) + END
    if BEGIN in text:
        text = text[:text.index(BEGIN)] + block + text[text.index(END) + len(END):]
    else:
        text = text.replace(SECTION_END, block + "\n\n" + SECTION_END)
    Path(results_md).write_text(text)
    print(block)


if __name__ == "__main__":
    main(*sys.argv[1:])

"""The paper's §5 simulation experiment from Python, with the quick settings.

Records demonstrations in MJX, runs the train/test permutations for the mixture and the
single expert, drives closed-loop laps with the learned model after one demonstration, prints
the results table (ours beside the paper's) and writes the JSON and the figures. The same as
``ladjax reproduce --quick``; drop ``quick()`` for the paper's full protocol.

    python examples/reproduce_quick.py [--course sim|real] [--out examples/output/reproduce]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm.auto import tqdm

from ladjax.experiments.figures import write_figures
from ladjax.experiments.reproduce import (
    ReproduceConfig,
    format_table,
    run_reproduce,
    to_jsonable,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="sim", choices=["sim", "real"])
    ap.add_argument("--out", default=str(Path(__file__).parent / "output" / "reproduce"))
    args = ap.parse_args()

    config = ReproduceConfig.quick(course=args.course)  # 4 demos, 3 permutations, 6 laps
    result = run_reproduce(config, progress=lambda desc, total: tqdm(desc=desc, total=total))
    print(format_table(result.summary))

    out = Path(args.out)
    paths = write_figures(result, out)
    name = result.summary["course"]
    (out / f"{name}_results.json").write_text(json.dumps(to_jsonable(result.summary), indent=2))
    for p in paths:
        print("wrote", p)


if __name__ == "__main__":
    main()

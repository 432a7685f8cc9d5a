"""Where a UR5 policy's episodes stop: the furthest stage per held-out state, for BC and its residual.

Prints the markdown tables of ``rrlfd.eval.stages``: for each evaluation the episodes per furthest stage
(Bowl: not grasped, grasped, lifted, over the bowl, success), and for two on the same states which stage each
state moved from and to. Evaluations written before the ``stage`` column existed must be run again
(``rrlfd eval --policy RUN --episodes 200 --seed 5000 --out DIR``).

    python benchmarks/failure_stages.py --task bowl BC=runs/bc/eval/seed5000_n200 \
        "residual 50k"=runs/residual/eval/residual_000050000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rrlfd.errors import report_errors
from rrlfd.eval.stages import stages_markdown


def _labelled(text: str) -> tuple[str, Path]:
    """LABEL=EVAL_DIR, split at the first ``=`` after which an existing directory is named (a grid cell's
    path has ``=`` in it, and so may a label: ``c=0.1=cells/bowl/td3-fast-c/c=0.1/seed2/run/eval/...``)."""
    splits = [i for i, char in enumerate(text) if char == "="]
    i = next((i for i in splits if Path(text[i + 1 :]).is_dir()), splits[0] if splits else -1)
    if i <= 0 or i == len(text) - 1:
        raise argparse.ArgumentTypeError(f"expected LABEL=EVAL_DIR, got {text!r}")
    return text[:i], Path(text[i + 1 :])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, help="the UR5 task the evaluations ran (pick, bowl, push)")
    parser.add_argument("evals", nargs="+", type=_labelled, help="LABEL=EVAL_DIR, one per evaluation")
    args = parser.parse_args(argv)
    return report_errors(lambda: print("\n".join(stages_markdown(args.task, args.evals))))


if __name__ == "__main__":
    sys.exit(main())

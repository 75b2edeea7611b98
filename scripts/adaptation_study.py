"""The online-adaptation table of docs/guide/adaptation.md: `nop.studies.adaptation` (the paper's
loop on each plant of `nop mismatch`, nominal, adaptive and true models), written as JSON to the
path given (default out/adaptation_study.json).

    .venv/bin/python scripts/adaptation_study.py [out.json]
"""

from __future__ import annotations

import sys
from pathlib import Path

from nop.studies.adaptation import AdaptationOptions, run


def main(out: Path) -> None:
    run(AdaptationOptions(out=out))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else str(AdaptationOptions().out)))

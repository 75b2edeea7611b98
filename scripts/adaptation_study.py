"""The online-adaptation table of docs/guide/adaptation.md: the paper's loop (20 s, RMS
tracking error after 1 s) on each plant of `nop mismatch`, seeds 0–2, with the nominal
model, adapting what the mismatch is (`nop.studies.mismatch.ADAPT`), adapting everything
(`nop.studies.mismatch.ADAPT_ALL`) and the true model. Writes JSON lines and a summary with the
provenance (commit, machine) to the path given (default out/adaptation_study.json).

    .venv/bin/python scripts/adaptation_study.py [out.json]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import nop
from nop.config import atomic_write_text
from nop.machine import provenance
from nop.studies.mismatch import ADAPT, ADAPT_ALL, FULL, make_plant


def main(out: Path) -> None:
    nominal = nop.Robot.xarm6()
    rows = []
    started = time.perf_counter()
    for kind, sizes in FULL.items():
        for size in sizes:
            plant = make_plant(nominal, kind, size)
            config = nop.Config(plant_substeps=plant.stable_substeps(nop.Config().dt))
            for seed in (0, 1, 2):
                row: dict = {"kind": kind, "size": size, "seed": seed}
                runs = {
                    "nominal": dict(model_robot=nominal),
                    "known": dict(model_robot=plant),
                    "adaptive": dict(model_robot=nominal, adapt=ADAPT[kind] or True),
                    "adaptive_all": dict(model_robot=nominal, adapt=ADAPT_ALL),
                }
                for name, kw in runs.items():
                    try:
                        r = nop.simulate(robot=plant, seed=seed, config=config, **kw)
                    except nop.DivergenceError as e:
                        row[name] = {"diverged_at": e.time}
                        continue
                    row[name] = {"rms_tracking_error": r.metrics(skip=1.0)["rms_tracking_error"]}
                    if r.adaptation is not None:
                        tr = r.adaptation
                        at = int(np.searchsorted(tr["t"], 5.0))
                        row[name]["estimate_at_5s"] = dict(zip(tr["names"], tr["estimates"][at].tolist()))
                print(json.dumps(row), flush=True)
                rows.append(row)
    result = {
        "rows": rows,
        "adapt": {"per_kind": ADAPT, "all": ADAPT_ALL},
        "closed_loop": {**nop.Config().to_dict(), "sampling": nop.Sampling.paper().to_dict()},
        "provenance": provenance(),
        "wall_s": time.perf_counter() - started,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=2))
    print(f"wrote {out} in {result['wall_s']:.0f} s")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/adaptation_study.json"))

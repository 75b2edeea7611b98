"""Test error against training-set size at a fixed training budget (issue 16, part 1).

Trains one operator per dataset size with `training/train_fno.py` (generated pairs of the
paper's distribution, seed 0; the fresh test pairs of seed 1000), all with the same time
budget, learning rate and number of warm-up *steps* (the warm-up in epochs scales as
1/size), `--jobs` runs at a time on one thread each. Then reads every run's model card
and writes the curve (sizes, epochs run, validation and test z-scored MSE, seconds) as
JSON next to the runs, and a plot.

    python scripts/data_curve.py --case 2 --sizes 20000 50000 100000 200000 --minutes 10
    python scripts/data_curve.py --case 2 --sizes 20000 200000 --collect   # read the cards only

Each run's card keeps its recipe and its per-epoch curve (`history`); the JSON keeps the
command of every run.

It stays a script: each run is `training/train_fno.py` as its own process, one thread and log each,
for tens of minutes (the package runs no script), and the JSON keeps each run's command line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_args(case: int, n: int, minutes: float, lr: float, warmup_steps_at_20k: float, out: Path, extra: list[str]) -> list[str]:
    warmup = warmup_steps_at_20k * 20000 / n
    return [
        sys.executable,
        str(ROOT / "training" / "train_fno.py"),
        "--case",
        str(case),
        "--n",
        str(n),
        "--max-minutes",
        f"{minutes:g}",
        "--epochs",
        "600",
        "--lr",
        f"{lr:g}",
        "--warmup",
        f"{warmup:g}",
        "--threads",
        "1",
        "--out",
        str(out),
        *extra,
    ]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", type=int, choices=(1, 2), default=2)
    p.add_argument("--sizes", type=int, nargs="+", default=[20000, 50000, 100000, 200000])
    p.add_argument("--minutes", type=float, default=10.0, help="training budget of every run (--max-minutes)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=float, default=5.0, help="warm-up epochs at 20 000 pairs (the same steps at every size)")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (one thread each)")
    p.add_argument("--out", default="out/curve", help="folder of the runs and of curve_case<case>.json / .png")
    p.add_argument("--collect", action="store_true", help="only read the runs' cards and write the curve")
    p.add_argument("extra", nargs="*", help="further train_fno.py options, after --")
    args = p.parse_args(argv)
    out = Path(args.out)
    prefix = "p" if args.case == 2 else "m"
    runs = {n: out / f"{prefix}_{n}" for n in args.sizes}
    commands = {n: run_args(args.case, n, args.minutes, args.lr, args.warmup, runs[n], args.extra) for n in args.sizes}
    if not args.collect:
        out.mkdir(parents=True, exist_ok=True)
        pending = list(args.sizes)
        active: list[tuple[int, subprocess.Popen]] = []
        while pending or active:
            while pending and len(active) < args.jobs:
                n = pending.pop(0)
                log = open(out / f"{prefix}_{n}.log", "w")
                print(f"start {n} pairs: {' '.join(commands[n][1:])}", flush=True)
                active.append((n, subprocess.Popen(commands[n], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)))
            time.sleep(5)
            for n, proc in list(active):
                if proc.poll() is not None:
                    active.remove((n, proc))
                    if proc.returncode:
                        print(f"run with {n} pairs failed (exit {proc.returncode}); see {out / f'{prefix}_{n}.log'}", file=sys.stderr)
                        return 1
                    print(f"done {n} pairs", flush=True)
    rows = []
    stem = "case2" if args.case == 2 else "case1"
    for n in args.sizes:
        cards = sorted(runs[n].glob(f"*_{stem}.json"))
        if not cards:
            print(f"no model card in {runs[n]}: run it first (without --collect)", file=sys.stderr)
            return 1
        card = json.loads(cards[0].read_text())
        training, metrics = card["training"], card["metrics"]
        rows.append(
            {
                "n": n,
                "train_pairs": round(n * (1 - training["recipe"]["val_fraction"])),
                "epochs": training["epochs_run"],
                "train_seconds": training["train_seconds"],
                "validation_zscored_mse": metrics["validation"]["zscored_mse"],
                "test_zscored_mse": metrics["test"]["zscored_mse"],
                "best_validation_loss": training["best_validation_loss"],
                "card": str(cards[0]),
                "git_commit": card["provenance"]["git_commit"],
                "command": " ".join(commands[n][1:]),
            }
        )
    result = {"case": args.case, "minutes": args.minutes, "lr": args.lr, "hardware": card.get("hardware"), "runs": rows}
    target = out / f"curve_case{args.case}.json"
    target.write_text(json.dumps(result, indent=1) + "\n")
    for r in rows:
        print(f"{r['n']:>7} pairs  {r['epochs']:>4} epochs  {r['train_seconds'] / 60:5.1f} min  test z-MSE {r['test_zscored_mse']:.2e}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"wrote {target} (no matplotlib: no plot)")
        return 0
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.loglog([r["n"] for r in rows], [r["test_zscored_mse"] for r in rows], "o-", label="test (fresh pairs)")
    ax.loglog([r["n"] for r in rows], [r["validation_zscored_mse"] for r in rows], "s--", label="validation")
    ax.axhline(1e-4, color="grey", lw=0.8, ls=":", label="the paper's 1e-4")
    ax.set_xlabel("pairs generated (80 % train)")
    ax.set_ylabel("z-scored MSE")
    ax.set_title(f"{'P̂' if args.case == 2 else 'M̂'}: {args.minutes:g} min on one thread per run")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / f"curve_case{args.case}.png", dpi=120)
    print(f"wrote {target} and {out / f'curve_case{args.case}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

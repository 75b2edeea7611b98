"""The generated parts of the docs site: option tables from the Rust owner, result tables from committed JSON.

A page asks for a generated block with a marker line of its own,

    <!-- nop:generated NAME -->

and this module replaces it with the Markdown that ``GENERATORS[NAME]`` builds. It is the
site's MkDocs hook (``hooks:`` in mkdocs.yml), so ``mkdocs build`` always renders the tables
from their sources, never from a copy:

- the option tables from the Rust core through the built extension: ``nop.Config.fields()``,
  ``nop.RolloutOptions.fields()``, ``nop.Unicycle.fields()``, ``nop.Compensator.describe_options()``,
  ``nop._core.VecArmEnv.describe_options()`` (the options of ``nop.adapters.gym``) and ``nop.describe_adaptation_options()``;
- the dataset, shard-manifest and model export formats from the docstrings of ``nop.dataset``,
  ``nop.dataset.shards`` and ``nop.operators.export`` (each the one definition of its format);
- the training-budget tables from ``docs/accuracy_budget.json`` (written from the runs' model cards
  by ``scripts/data_curve.py``), and the shipped-model table from the cards in ``models/``.

``--collect`` first copies the JSON each command wrote (``out/demo/results.json`` of ``nop demo``,
``out/pareto/pareto-D200ms.json``, ``out/envelope/envelope.json``, ``out/mismatch/mismatch.json``,
``out/bench/bench.json``, ``out/delays/delays.json``) to ``docs/results/data/``, where it is committed as the page's source;
the studies' pages render it with the study's own ``format_table``.

Run as a script it writes the expanded pages instead, for reading or diffing:

    python scripts/docs_results.py --collect --out out/docs-pages   # make docs-results
    python scripts/docs_results.py --check                # every marker resolves (mkdocs build --strict does too)
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
MODELS = ROOT / "python" / "nop" / "models"
DATA = DOCS / "results" / "data"
# The JSON each command writes, and where `--collect` commits it (a results page's source).
COLLECT = {
    "demo": ROOT / "out" / "demo" / "results.json",
    "pareto": ROOT / "out" / "pareto" / "pareto-D200ms.json",
    "envelope": ROOT / "out" / "envelope" / "envelope.json",
    "mismatch": ROOT / "out" / "mismatch" / "mismatch.json",
    "bench": ROOT / "out" / "bench" / "bench.json",
    "delays": ROOT / "out" / "delays" / "delays.json",
}
# The studies whose results pages are their command's own table (`format_table` of the
# study's module) of the committed JSON: name -> the command that writes it.
STUDIES = {"pareto": "nop pareto", "envelope": "nop envelope", "mismatch": "nop mismatch", "bench": "nop bench", "delays": "nop delays"}
# The results figures, each drawn by its study's `plot` from the committed JSON (`--figures`,
# make docs-results) and stamped with the JSON's digest (`nop.studies.plots.SOURCE_KEY`), so
# that a figure older than its data is a failing test (tests/test_docs_results.py). The demo's
# figure is `nop demo`'s own (its trajectories are not in results.json), copied by `--collect`.
FIGURES = {"pareto": "pareto", "envelope": "envelope", "mismatch": "mismatch", "delays": "delays"}
DEMO_FIGURE = (ROOT / "out" / "demo" / "figure.png", DOCS / "demo-figure.png")
MARKER = re.compile(r"^<!-- nop:generated ([\w-]+) -->$", re.MULTILINE)
# One line of a `describe()` table: name, default, [unit], meaning.
DESCRIBE_LINE = re.compile(r"^(\S+)\s+(.+?)\s+\[([^\]]*)\]\s{2}(.*)$")


def portable(value: object) -> object:
    """`value` (JSON) with this machine's paths made portable, for a file committed to the
    tree: a path inside the repository relative to it, one inside an installed package
    relative to its site-packages (``site-packages/onnxruntime/...``)."""
    if isinstance(value, dict):
        return {k: portable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [portable(v) for v in value]
    if isinstance(value, str):
        value = value.replace(f"{ROOT}/", "")
        # A path in this user's home (a cache: nop bench's Pinocchio build) as ~/...
        value = value.replace(f"{Path.home()}/", "~/")
        return re.sub(r"(?<![\w.-])/\S*/site-packages/", "site-packages/", value)
    return value


def _cell(value: object) -> str:
    text = value if isinstance(value, str) else json.dumps(value, ensure_ascii=False)
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _fields_table(fields: list[dict[str, Any]]) -> str:
    rows = [[f"`{f['name']}`", f"`{_cell(f['default'])}`", _cell(f["unit"]), _cell(f["doc"])] for f in fields]
    return _table(["field", "default", "unit", "meaning"], rows)


def _describe_table(text: str, what: str) -> str:
    rows = []
    for line in text.strip().splitlines():
        m = DESCRIBE_LINE.match(line)
        if m is None:
            raise ValueError(f"{what}: a line of describe() this script cannot read: {line!r}")
        name, default, unit, doc = m.groups()
        rows.append([f"`{name}`", f"`{_cell(default)}`", _cell(unit), _cell(doc)])
    return _table(["option", "default", "unit", "meaning"], rows)


def _nop() -> Any:
    import nop  # the built extension: `make build` or `maturin develop`

    return nop


def config_fields() -> str:
    return _fields_table(_nop().Config.fields())


def rollout_options_fields() -> str:
    return _fields_table(_nop().RolloutOptions.fields())


def unicycle_fields() -> str:
    return _fields_table(_nop().Unicycle.fields())


def compensator_options() -> str:
    return _describe_table(_nop().Compensator.describe_options(), "Compensator.describe_options()")


def env_options() -> str:
    return _describe_table(_nop()._core.VecArmEnv.describe_options(), "nop._core.VecArmEnv.describe_options()")


def adaptation_options() -> str:
    return _describe_table(_nop().describe_adaptation_options(), "describe_adaptation_options()")


def _module_doc(module: str) -> str:
    import importlib
    import inspect

    doc = inspect.getdoc(importlib.import_module(module)) or ""
    return f"From the docstring of `{module}`, the format's one definition:\n\n```text\n{doc}\n```"


def _budget() -> dict[str, Any]:
    return json.loads((DOCS / "accuracy_budget.json").read_text())


def _commit(run: dict[str, Any]) -> str:
    return f"`{str(run.get('git_commit', '?'))[:7]}{'+dirty' if str(run.get('git_commit', '')).endswith('+dirty') else ''}`"


def _machine(hw: dict[str, Any]) -> str:
    gpu = hw.get("gpu") or "no GPU"
    return f"{hw.get('cpu', '?')}, {hw.get('cpu_count', '?')} CPUs, {gpu}"


def budget_size_curve() -> str:
    block = _budget()["size_curve_10min"]
    runs = block["runs"]
    rows = [
        ["pairs generated"] + [f"{r['n']:,}".replace(",", " ") for r in runs],
        ["training pairs"] + [f"{r['train_pairs']:,}".replace(",", " ") for r in runs],
        [f"epochs in {block['minutes']:g} min"] + [str(r["epochs"]) for r in runs],
        ["validation z-scored MSE"] + [f"{r['validation_zscored_mse']:.1e}" for r in runs],
        ["test z-scored MSE"] + [f"{r['test_zscored_mse']:.1e}" for r in runs],
        ["commit"] + [_commit(r) for r in runs],
    ]
    head = ["", *(f"run {i + 1}" for i in range(len(runs)))]
    cmds = "\n".join(f"    python {r['command']}" for r in runs)
    return f"{_table(head, rows)}\n\nMachine: {_machine(block['hardware'])}. Commands, one per column:\n\n{cmds}"


def budget_levers() -> str:
    block = _budget()["levers_10min_100k"]
    rows = [
        [
            f"`{name}`",
            str(r["epochs"]),
            f"{r['validation_zscored_mse']:.1e}",
            f"{r['test_zscored_mse']:.1e}",
            _commit(r),
            f"`python {r['command']}`",
        ]
        for name, r in block.items()
    ]
    return _table(["run", "epochs", "validation z-scored MSE", "test z-scored MSE", "commit", "command"], rows)


def _card_row(label: str, r: dict[str, Any]) -> list[str]:
    arch = r.get("architecture", {})
    recipe = r.get("recipe", {})
    return [
        label,
        f"{arch.get('parameters', 0) / 1000:.0f} k",
        f"width {arch.get('width')}, grid {arch.get('grid')}, {arch.get('modes')} modes",
        f"{r['train_seconds'] / 60:.0f} min, {recipe.get('threads', '?')} thread(s)",
        str(r["epochs"]),
        f"{r['validation_zscored_mse']:.2e}",
        f"{r['test_zscored_mse']:.2e}",
        f"{100 * r['test_relative_l2']:.1f} %" if "test_relative_l2" in r else "—",
        _commit(r),
    ]


_CARD_HEAD = ["run", "parameters", "sizes", "training", "epochs", "val z-MSE", "test z-MSE", "relative L2 test", "commit"]


def budget_final() -> str:
    block = _budget()["final_30min"]
    rows = [_card_row(f"{'P̂' if k == 'case2' else 'M̂'}, 30 min", r) for k, r in block.items()]
    hw = next(iter(block.values()))["hardware"]
    return f"{_table(_CARD_HEAD, rows)}\n\nMachine: {_machine(hw)}."


def budget_compile() -> str:
    block = _budget()["compile_ab_30min"]
    rows = [_card_row(f"P̂, {k}", r) for k, r in block["case2"].items()]
    hw = next(iter(block["case2"].values()))["hardware"]
    return f"{_table(_CARD_HEAD, rows)}\n\n{block.get('note', '')}. Machine: {_machine(hw)}."


def demo_latest() -> str:
    result = json.loads((DATA / "demo.json").read_text())
    try:
        from nop.studies.demo import format_table
    except ImportError:  # the studies' package (issue 29 part 3)
        from nop.studies.demo import format_table  # type: ignore[no-redef]
    prov = result["provenance"]
    ort = result.get("onnxruntime", {}).get("version", "?")
    return (
        f"{format_table(result['rows'])}\n\n"
        f"`nop demo` (seed {result.get('seed', '?')}), nop {prov.get('nop_version', '?')}, commit {_commit(prov)}, "
        f"{prov.get('cpu', '?')} ({prov.get('cpu_count', '?')} CPUs, {prov.get('platform', '?')}), ONNX Runtime {ort}; "
        "from `docs/results/data/demo.json`, the run's `out/demo/results.json`."
    )


def _study_module(name: str) -> Any:
    """The study's module, ``nop.studies.<name>``."""
    import importlib

    return importlib.import_module(f"nop.studies.{name}")


def study_latest(name: str) -> str:
    """The committed run of study `name` (``docs/results/data/<name>.json``) as its command
    prints it, with the command, the commit, the machine and the wall time that made it."""
    source = DATA / f"{name}.json"
    if not source.exists():
        return f"*No committed run of `{STUDIES[name]}` yet: run it, then `make docs-results` and commit `docs/results/data/{name}.json`.*"
    result = json.loads(source.read_text())
    prov = result.get("provenance", {})
    wall = result.get("wall_s") or result.get("wall_seconds")
    mode = " `--quick`" if result.get("quick") else ""
    timing = f", {wall:.0f} s" if isinstance(wall, (int, float)) else ""
    return (
        f"{_study_module(name).format_table(result)}\n\n"
        f"`{STUDIES[name]}`{mode}, nop {prov.get('nop_version', '?')}, commit {_commit(prov)}, "
        f"{prov.get('cpu', '?')} ({prov.get('cpu_count', '?')} CPUs, {prov.get('platform', '?')}){timing}; "
        f"from `docs/results/data/{name}.json`, the run's `{COLLECT[name].relative_to(ROOT)}`."
    )


def study_answer(name: str, function: str = "answer") -> str:
    """The committed run's answer in its own words (``answer`` of the study's module)."""
    source = DATA / f"{name}.json"
    if not source.exists():
        return f"*No committed run of `{STUDIES[name]}` yet.*"
    return str(getattr(_study_module(name), function)(json.loads(source.read_text())))


SHIPPED = ["xarm6_case2", "xarm6_case1", "xarm6_case2_envelope", "xarm6_case1_envelope", "xarm6_residual"]


def shipped_models() -> str:
    rows = []
    for name in SHIPPED:
        card = json.loads((MODELS / f"{name}.json").read_text())
        arch, training, metrics = card["architecture"], card["training"], card["metrics"]
        val, test = metrics.get("validation", {}), metrics["test"]
        sizes = ", ".join(f"{k} {arch[k]}" for k in ("grid", "width", "layers", "modes") if arch.get(k) is not None)
        rows.append(
            [
                f"`{name}`",
                _cell(card.get("operator", "")),
                sizes or _cell(arch.get("class", "")),
                f"{arch['parameters'] / 1000:.0f} k",
                f"{training.get('epochs_run', '?')} epochs, {training['train_seconds'] / 60:.0f} min, "
                f"{training.get('threads', '?')} thread(s)",
                f"{val['zscored_mse']:.1e} / {test['zscored_mse']:.1e}" if val else f"{test['zscored_mse']:.1e}",
                f"{100 * test['relative_l2']:.2g} %",
                f"{test['max_abs_error']:.2g}",
                _commit(card["provenance"]),
                _machine(card["hardware"]),
            ]
        )
    head = ["model", "operator", "sizes", "parameters", "training", "z-scored MSE val / test", "relative L2 test", "max error test"]
    return _table([*head, "commit", "machine"], rows)


GENERATORS: dict[str, Callable[[], str]] = {
    "config-fields": config_fields,
    "rollout-options-fields": rollout_options_fields,
    "unicycle-fields": unicycle_fields,
    "compensator-options": compensator_options,
    "env-options": env_options,
    "adaptation-options": adaptation_options,
    "budget-size-curve": budget_size_curve,
    "budget-levers": budget_levers,
    "budget-final": budget_final,
    "budget-compile": budget_compile,
    "shipped-models": shipped_models,
    "demo-latest": demo_latest,
    **{f"{name}-latest": (lambda name=name: study_latest(name)) for name in STUDIES},
    "delays-answer": lambda: study_answer("delays"),
    "pareto-answer": lambda: study_answer("pareto"),
    "envelope-answer": lambda: study_answer("envelope"),
    "mismatch-answer": lambda: study_answer("mismatch", "short_answer"),
    "format-dataset": lambda: _module_doc("nop.dataset.format"),
    "format-shards": lambda: _module_doc("nop.dataset.shards"),
    "format-export": lambda: _module_doc("nop.operators.export"),
    "format-log": lambda: _module_doc("nop.identify"),
}


def expand(markdown: str, where: str = "") -> str:
    def one(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in GENERATORS:
            raise KeyError(f"{where}: no generator named {name!r} (have: {', '.join(GENERATORS)})")
        return f"{GENERATORS[name]()}\n\n*Generated by `scripts/docs_results.py` ({name}).*"

    return MARKER.sub(one, markdown)


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    """The MkDocs hook."""
    return expand(markdown, page.file.src_path)


def stamp_demo_figure(source: Path, target: Path) -> Path:
    """`nop demo`'s figure copied to docs/, its PNG stamped with the digest of the committed
    demo.json it was made with (the same run: `--collect` copies both)."""
    import io

    from PIL import Image, PngImagePlugin

    from nop.config import atomic_write_bytes
    from nop.studies import plots

    info = PngImagePlugin.PngInfo()
    info.add_text(plots.SOURCE_KEY, plots.source_digest((DATA / "demo.json").read_bytes()))
    buf = io.BytesIO()
    with Image.open(source) as im:
        im.save(buf, format="png", pnginfo=info)
    atomic_write_bytes(target, buf.getvalue())
    return target


def draw_figure(name: str) -> Path:
    """docs/<name>.png drawn by ``nop.studies.<name>.plot`` from docs/results/data/<name>.json,
    stamped with that JSON's digest."""
    import importlib

    from nop.studies import plots

    raw = (DATA / f"{name}.json").read_bytes()
    study = importlib.import_module(f"nop.studies.{FIGURES[name]}")
    fig = study.plot(json.loads(raw))
    (written,) = plots.save(fig, DOCS / name, source=raw, formats=("png",))
    return written


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--out", type=Path, help="write every page with a marker, expanded, under this folder")
    parser.add_argument("--check", action="store_true", help="only check that every marker resolves")
    parser.add_argument("--collect", action="store_true", help="first copy each command's JSON (out/...) into docs/results/data/")
    parser.add_argument("--figures", action="store_true", help="redraw docs/<study>.png from docs/results/data/<study>.json")
    args = parser.parse_args()
    if args.collect:
        for name, source in COLLECT.items():
            if source.exists():
                DATA.mkdir(parents=True, exist_ok=True)
                from nop.config import atomic_write_text

                data = portable(json.loads(source.read_text()))
                atomic_write_text(DATA / f"{name}.json", json.dumps(data, indent=2) + "\n")
                print(f"{source.relative_to(ROOT)} -> {(DATA / f'{name}.json').relative_to(ROOT)}")
        source, target = DEMO_FIGURE
        if source.exists():
            print(f"{source.relative_to(ROOT)} -> {stamp_demo_figure(source, target).relative_to(ROOT)}")
    if args.figures:
        for name in FIGURES:
            print(draw_figure(name).relative_to(ROOT))
    for page in sorted(DOCS.rglob("*.md")):
        text = page.read_text()
        if not MARKER.search(text):
            continue
        expanded = expand(text, str(page.relative_to(ROOT)))
        if args.out and not args.check:
            target = args.out / page.relative_to(DOCS)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(expanded)
            print(target)
    return 0


if __name__ == "__main__":
    sys.exit(main())

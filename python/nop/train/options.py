"""The typed training API's values: what one training run is told (`FnoTrainOptions`,
`ResidualTrainOptions`) and what it gives back (`TrainResult`).

Every option is defined here once, with its unit and default; the command lines
(``training/train_fno.py``, ``training/train_residual.py``) read their flags' defaults from
these fields, and a model card's ``training.recipe`` records the fields as the run used them.
No torch here: a study builds its options without PyTorch, and `nop.train.fit_fno` /
`nop.train.fit_residual` import it when they run."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nop import _core

FAMILIES = ("fno", "deeponet")
"""The operator families `FnoTrainOptions.family` names."""

ARCHITECTURE_KEYS = ("width", "layers", "modes", "grid")
"""The sizes of an operator: a recipe's belong to its family (another family keeps its own defaults)."""

RECIPE_KEYS = (
    "n",
    "data_seed",
    "test_n",
    "test_seed",
    "epochs",
    "max_minutes",
    "batch_size",
    "lr",
    "warmup",
    "patience",
    "weight_decay",
    "loss",
    "val_fraction",
    "seed",
    "width",
    "layers",
    "modes",
    "grid",
    "threads",
    "compile",
)
"""The options a model card's recipe sets (not where the data or output went)."""


def shipped_recipe(case: int, family: str = "fno") -> dict[str, Any]:
    """The training options recorded in the shipped model card of `case` (without the sizes
    for another `family` than the FNO's)."""
    from nop.operators.export import bundled_model

    recipe = _core.ModelCard.load(bundled_model(case)).to_dict()["training"]["recipe"]
    keys = RECIPE_KEYS if family == "fno" else tuple(k for k in RECIPE_KEYS if k not in ARCHITECTURE_KEYS)
    return {k: recipe[k] for k in keys if k in recipe}


@dataclass
class FnoTrainOptions:
    """One Case 1 (M̂) or Case 2 (P̂) operator's training run (`nop.train.fit_fno`).

    The defaults are the paper's recipe; `FnoTrainOptions.shipped` starts from the shipped
    models' recipe instead (what ``train_fno.py`` does without ``--recipe paper``). The field
    order is the card's: ``training.recipe`` lists every field but ``quiet``, ``overwrite`` and
    ``robot_name``, in this order."""

    case: int = 2
    """1: the trajectory operator M̂; 2: the predictor operator P̂."""
    recipe: str = "paper"
    """Where the unset options' values came from, recorded on the card: ``paper`` (these
    defaults) or ``shipped`` (the shipped model card's recipe, `FnoTrainOptions.shipped`)."""
    family: str = "fno"
    """``fno``, or ``deeponet`` (Case 2 only; its own sizes: width 256, 3 layers, 20 history
    bins unless given)."""
    overwrite: bool = False
    """Allow replacing an existing model in `out` (refused otherwise, the shipped ones above all)."""
    data: str | None = None
    """A nop dataset (``.npz`` or a sharded folder); None: generate `n` pairs with `nop.rollouts`."""
    urdf: str | None = None
    """The robot's URDF; None: the one the dataset records, else the bundled xArm6. With `data`
    it must have the dataset's dynamics."""
    robot: str | None = None
    """The bundled robot (``xarm6``; the default without `urdf`)."""
    lock: list[tuple[str, float]] = field(default_factory=list)
    """Joints of `urdf` held fixed, (name, value in rad or m), as ``nop rollouts --lock``."""
    n: int = field(default_factory=lambda: _core.RolloutOptions().n_pairs)
    """Pairs to generate when `data` is None (`nop.RolloutOptions().n_pairs`, 20 000)."""
    data_seed: int = 0
    """Seed of the generated training data."""
    test_n: int = 2000
    """Pairs in the fresh test set (another seed, the training data's distribution); 0: none."""
    test_seed: int = 1000
    """Seed of the fresh test set."""
    out: str = "out/train"
    """Output folder of the ``.onnx``, its card and the checkpoint."""
    name: str | None = None
    """File stem; None: ``<robot name>_case<case>`` (what ``nop demo --models`` looks for)."""
    epochs: int = 500
    """At most this many epochs."""
    max_minutes: float | None = None
    """Training time budget, min; None: no budget (the epochs or early stopping end it)."""
    batch_size: int | None = None
    """Global batch, pairs; None: 256 (Case 2) / 128 (Case 1), as the paper."""
    lr: float = 5e-4
    """Peak learning rate (Adam; linear warm-up, then cosine to 0)."""
    warmup: float = 5
    """Warm-up, epochs (fractions allowed: the rate is set at every step)."""
    patience: int = 60
    """Early stopping: epochs without a validation improvement."""
    weight_decay: float = 0.0
    """Adam's weight decay."""
    loss: str = "change"
    """``change``: MSE of the normalised change from the measurement, every channel alike;
    ``zscored``: the same with channel weights that make it the z-scored MSE (the metric)."""
    val_fraction: float = 0.2
    """Share of the pairs held out for validation (seeded by `seed`)."""
    seed: int = 0
    """torch, NumPy and split seed."""
    width: int | None = None
    """Hidden channels; None: the family's paper size."""
    layers: int | None = None
    """Layers; None: the family's paper size."""
    modes: int | None = None
    """Fourier modes (FNO only); None: the paper's."""
    grid: int | None = None
    """FNO grid points (divides the history length), or DeepONet history bins; None: the
    history length (FNO) / 20 (DeepONet)."""
    device: str = "auto"
    """``auto`` (a GPU when present), ``cpu`` or ``cuda``."""
    threads: int | None = None
    """torch CPU threads; None: all cores."""
    compile: bool = False
    """Train through ``torch.compile`` (single process only)."""
    resume: bool = False
    """Continue from ``<out>/<name>.ckpt``."""
    no_export: bool = False
    """Train and evaluate, write no ``.onnx`` or card."""
    quiet: bool = False
    """No progress lines."""
    robot_name: str | None = None
    """The name a default file stem begins with; None: the data's robot or system (set by
    `nop.train.fit_fno`)."""

    def __post_init__(self) -> None:
        # A path given as a Path is recorded (checkpoint, card) as its text, as the command line's.
        for key in ("data", "urdf", "out"):
            value = getattr(self, key)
            if isinstance(value, Path):
                setattr(self, key, str(value))

    @classmethod
    def shipped(cls, case: int, family: str = "fno", **given: Any) -> FnoTrainOptions:
        """Options of `case` from the shipped models' recipe (their model card's
        ``training.recipe``; a DeepONet keeps its own sizes), overridden by `given`."""
        recipe = shipped_recipe(case, family)
        return cls(**{**recipe, **given, "case": case, "family": family, "recipe": "shipped"})


@dataclass
class ResidualTrainOptions:
    """One residual operator's training run (`nop.train.fit_residual`): a network that
    corrects the coarse numerical predictor. The field order is the card's:
    ``training.recipe`` lists every field but ``quiet`` and ``overwrite``."""

    out: str = "out/train"
    """Folder for the ``.onnx`` and its card."""
    name: str = "xarm6_residual"
    """Model file stem."""
    data: str | None = None
    """A dataset of `nop.rollouts` (``.npz`` or a sharded folder); None: generate `n` pairs."""
    n: int = 100_000
    """Training pairs to generate."""
    seed: int = 0
    """Rollout seed of the training pairs; also the split's, the shuffle's and torch's."""
    amplitude_range: tuple[float, float] = (0.0, 0.5)
    """Reference amplitude drawn per rollout, rad (lo, hi)."""
    frequency_range: tuple[float, float] = (0.2, 1.5)
    """Reference frequency drawn per rollout, rad/s (lo, hi)."""
    paper_phases: bool = False
    """The paper's phases linspace(0, π/2, nv) instead of random ones."""
    coarse_step: float = 0.05
    """RK4 step of the base numerical predictor, s."""
    bins: int = 20
    """Windows the input history is averaged over."""
    width: int = 128
    """Hidden units per layer."""
    activation: str = "tanh"
    """``tanh``, ``gelu`` or ``relu``."""
    depth: int = 3
    """Hidden layers."""
    lr: float = 2e-3
    """Peak learning rate (Adam, cosine decay over the budget)."""
    weight_decay: float = 0.0
    """Adam's weight decay."""
    batch_size: int = 256
    """Pairs per step."""
    max_minutes: float = 10.0
    """Training wall-time budget, min."""
    max_epochs: int = 10_000
    """At most this many epochs."""
    val_fraction: float = 0.05
    """Share of the pairs held out for validation."""
    test_pairs: int = 2000
    """Fresh pairs (seed `test_seed`) for the card's test metrics."""
    test_seed: int = 1000
    """Seed of the fresh test pairs."""
    threads: int = 1
    """torch threads."""
    overwrite: bool = False
    """Replace an existing model."""
    quiet: bool = False
    """No progress lines."""

    def __post_init__(self) -> None:
        for key in ("data", "out"):
            value = getattr(self, key)
            if isinstance(value, Path):
                setattr(self, key, str(value))


@dataclass
class TrainResult:
    """What one training run made."""

    name: str
    """The model's file stem."""
    model: Path | None
    """The ``.onnx`` written (its card beside it, ``.json``); None without an export
    (`FnoTrainOptions.no_export`, or a torchrun rank but 0)."""
    card: dict[str, Any] | None
    """The model card written, None without an export."""
    metrics: dict[str, Any]
    """Validation and test figures (`nop.metrics`: z-scored MSE, relative L2, max error), as on the card."""
    epochs_run: int
    """Epochs trained in all (a resumed run's included)."""
    stop_reason: str
    """Why training stopped (epochs, early stopping, the time budget)."""
    train_seconds: float
    """Training time, s (data generation and evaluation not included)."""
    weights_agree: bool = True
    """Whether every torchrun rank ended with the same weights (always True in one process)."""

    @property
    def exit_code(self) -> int:
        """The command line's exit status: 0, or 1 when the ranks' weights differ."""
        return 0 if self.weights_agree else 1

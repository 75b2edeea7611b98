"""Training nop's operators (needs ``nop[train]``: PyTorch).

`nop.train.fno` trains the Case 1 (M̂) and Case 2 (P̂) operators (FNO or DeepONet) and
`nop.train.residual` the residual correction of the coarse numerical predictor; the scripts
``training/train_fno.py`` and ``training/train_residual.py`` call their ``cli()``. The FNO's
training is split by concern: `data` (pairs, split, σ), `model` (architecture, normalisation,
loss), `loop` (schedule, epochs, DDP steps, evaluation), `distributed` (torchrun's world and
collectives), `checkpoint` (atomic, verified, resumable) and `card` (the model card).
"""

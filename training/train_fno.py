#!/usr/bin/env python
"""Train the Case 1 (M̂) and/or Case 2 (P̂) operators and export them to ONNX: `nop.train.fno`
(``python training/train_fno.py --help`` for the options; ``torchrun`` for DDP)."""

import sys

from nop.train.fno import cli

if __name__ == "__main__":
    sys.exit(cli())

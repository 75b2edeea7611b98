#!/usr/bin/env python
"""Train a residual operator (the coarse numerical predictor's correction) and export it to
ONNX: `nop.train.residual` (``python training/train_residual.py --help`` for the options)."""

import sys

from nop.train.residual import main

if __name__ == "__main__":
    sys.exit(main())

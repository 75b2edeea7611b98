"""The operators: their torch modules and their folded inference form, the cost of one
evaluation, ONNX export and model cards.

* `nop.operators.fno`: the Fourier neural operators (Case 1 M̂, Case 2 P̂);
* `nop.operators.fno_inference`: their folded, export-ready form (and the DeepONet's);
* `nop.operators.deeponet`: the Case 2 DeepONet;
* `nop.operators.residual`: the residual correction of the coarse numerical predictor;
* `nop.operators.cost`: operations and bytes per evaluation.
* `nop.operators.export`: ONNX export, model cards and the bundled models.

Importing this package imports nothing (torch comes with the modules that need it).
"""

"""How close the neural operators come to what one core allows.

For each model: its FLOPs and constant bytes per evaluation (`nop.operators.cost.operator_cost`,
from the card's architecture), the floor they imply on this core, its latency in the
Rust loop (`nop._core.time_predictor`, one thread), and the fraction of the floor
reached. The floor is the larger of

* the FLOPs at this core's single-thread SGEMM rate, measured with ONNX Runtime on
  one MatMul of `--gemm` cubed (the rate the loop's own library reaches), and
* the constants read once at the rate ONNX Runtime streams a weight matrix of the
  model's size through a batch-1 MatMul (the memory-bound case at batch 1), minus
  the cost of an empty session run.

    python scripts/operator_floor.py                      # the bundled P̂ and M̂
    python scripts/operator_floor.py --models a.onnx b.onnx

It stays a script: a probe of this machine that prints a table and writes no record; it builds its
probe graphs with the onnx package, which nop needs only for training (the train extra).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

import nop
from nop import _core
from nop.operators.cost import floor_seconds, operator_cost
from nop.operators.export import bundled_model


def _session(nodes, inputs, output, initializers):
    graph = helper.make_graph(nodes, "g", inputs, [output], initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])


def _median_seconds(session, feeds, runs: int) -> float:
    for _ in range(max(20, runs // 10)):
        session.run(None, feeds)
    times = np.empty(runs)
    for i in range(runs):
        start = time.perf_counter()
        session.run(None, feeds)
        times[i] = time.perf_counter() - start
    return float(np.median(times))


def _matmul(m: int, k: int, n: int):
    """A session computing (m × k) input · (k × n) constant, and its feeds."""
    rng = np.random.default_rng(0)
    b = numpy_helper.from_array(rng.standard_normal((k, n)).astype(np.float32), "B")
    a = helper.make_tensor_value_info("A", TensorProto.FLOAT, (m, k))
    y = helper.make_tensor_value_info("Y", TensorProto.FLOAT, (m, n))
    session = _session([helper.make_node("MatMul", ["A", "B"], ["Y"])], [a], y, [b])
    return session, {"A": rng.standard_normal((m, k)).astype(np.float32)}


def gemm_rate(size: int, runs: int = 200) -> float:
    """Single-thread SGEMM FLOP/s of ONNX Runtime at size × size × size."""
    session, feeds = _matmul(size, size, size)
    return 2 * size**3 / _median_seconds(session, feeds, runs)


def weight_stream_rate(weight_bytes: int, runs: int = 2000) -> float:
    """Bytes/s at which ONNX Runtime reads a constant (512 × n) weight of `weight_bytes`
    through a batch-1 MatMul, less an empty run's overhead."""
    n = max(16, weight_bytes // (4 * 512))
    empty, feeds0 = _matmul(1, 1, 1)
    session, feeds = _matmul(1, 512, n)
    seconds = _median_seconds(session, feeds, runs) - _median_seconds(empty, feeds0, runs)
    return 4 * 512 * n / seconds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", help="model files (default the bundled P̂ and M̂)")
    ap.add_argument("--gemm", type=int, default=256, help="SGEMM size for the rate (default 256)")
    ap.add_argument("--samples", type=int, default=3000, help="timed predictions per model (default 3000)")
    args = ap.parse_args(argv)
    paths = args.models or [str(bundled_model(2)), str(bundled_model(1))]
    robot, config = nop.Robot.xarm6(), nop.Config()
    rate = gemm_rate(args.gemm)
    print(f"single-thread SGEMM {args.gemm}³ in ONNX Runtime {ort.__version__}: {rate / 1e9:.0f} GFLOP/s")
    print("| model | MFLOP | constants | weight stream | compute floor | memory floor | Rust loop median | of the floor |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for path in paths:
        card = nop.ModelCard.load(path).to_dict()
        cost = operator_cost(card["architecture"])
        stream = weight_stream_rate(cost["weight_bytes"])
        floor = floor_seconds(cost, rate, stream)
        times = _core.time_predictor(robot, config, f"case{card['case']}", args.samples, model=path, threads=1)
        median = float(np.median(times[args.samples // 10 :]))
        print(
            f"| {card['name']} | {cost['flops'] / 1e6:.2f} | {cost['weight_bytes'] / 1e6:.2f} MB | {stream / 1e9:.0f} GB/s "
            f"| {1e6 * cost['flops'] / rate:.1f} µs | {1e6 * cost['weight_bytes'] / stream:.1f} µs "
            f"| {1e6 * median:.1f} µs | {100 * floor / median:.0f} % |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

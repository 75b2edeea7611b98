"""The whole pipeline for a robot of your own, from the shell (issue 17, part 2):

    nop rollouts --urdf arm3.urdf --n 4000 --out data.npz
    python training/train_fno.py --case 2 --data data.npz --out models/ --epochs 200 ...
    nop demo --urdf arm3.urdf --models models/

on a small 3-DoF arm written here, with two minutes of training (200 epochs, so that
the result does not depend on the machine's load; 4 minutes at most); then the
closed loop with the trained Case 2 operator must track like the numerical
predictor, and the model card must refuse another robot.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("onnxscript")  # torch's ONNX exporter

import nop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# A yaw joint, then two pitch joints with the arm along x at q = 0 (gravity loads them); rods
# of 0.3 m, 1.5 and 1 kg on a 2 kg base link; effort limits 40, 40, 20 N·m.
ARM3 = """<robot name="arm3">
  <link name="base"/>
  {links}
  <joint name="yaw" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="40" velocity="3"/></joint>
  <joint name="shoulder" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="40" velocity="3"/></joint>
  <joint name="elbow" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="20" velocity="3"/></joint>
</robot>
"""


def _link(name: str, mass: float, length: float, along_x: bool) -> str:
    side, thin = mass * length**2 / 12, mass * 0.002
    ixx, iyy, izz = (thin, side, side) if along_x else (side, side, thin)
    origin = f"{length / 2} 0 0" if along_x else f"0 0 {length / 2}"
    return (
        f'<link name="{name}"><inertial><origin xyz="{origin}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def arm3_urdf() -> str:
    return ARM3.format(links="\n  ".join([_link("l1", 2.0, 0.1, False), _link("l2", 1.5, 0.3, True), _link("l3", 1.0, 0.3, True)]))


def _run(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert r.returncode == 0, f"{argv}: {r.stderr[-3000:]}"
    return r


def test_rollouts_train_demo_on_a_3dof_urdf(tmp_path):
    urdf = tmp_path / "arm3.urdf"
    urdf.write_text(arm3_urdf())
    data, models, demo = tmp_path / "data.npz", tmp_path / "models", tmp_path / "demo"

    _run("-m", "nop.cli", "rollouts", "--urdf", str(urdf), "--n", "4000", "--out", str(data), "--no-progress")
    ds = nop.Dataset.load(data)
    assert ds.nv == 3 and ds.joint_names == ["yaw", "shoulder", "elbow"]
    robot = nop.Robot.from_urdf(urdf)
    assert ds.metadata["robot"]["dynamics_hash"] == robot.dynamics_hash
    assert ds.config.use_urdf_effort_limits  # every joint has an effort limit: the clip is at them

    tiny = ["--width", "16", "--layers", "2", "--modes", "8", "--grid", "50", "--threads", "1", "--test-n", "500", "--quiet"]
    _run(
        "training/train_fno.py",
        "--case",
        "2",
        "--data",
        str(data),
        "--out",
        str(models),
        "--epochs",
        "200",
        "--max-minutes",
        "4",
        *tiny,
        timeout=600,
    )
    onnx = models / "arm3_case2.onnx"
    card = nop.ModelCard.load(onnx)
    assert card.joint_names == ["yaw", "shoulder", "elbow"] and card.dynamics_hash == robot.dynamics_hash

    # A model for another robot is refused: other masses (same joints), or another robot altogether.
    heavier = robot.with_scaled_inertias(1.1)
    with pytest.raises(nop.ConfigError, match="dynamics_hash"):
        card.check(heavier, ds.config)
    with pytest.raises(nop.ConfigError, match="robot.nv"):
        card.check(nop.Robot.xarm6(), ds.config)

    r = _run("-m", "nop.cli", "demo", "--urdf", str(urdf), "--models", str(models), "--duration", "10", "--out", str(demo))
    assert "Case 1 left out" in r.stdout or "case 1 left out" in r.stdout  # only P̂ was trained
    result = json.loads((demo / "results.json").read_text())
    rows = {row["method"]: row for row in result["rows"]}
    assert "Case 1" not in rows and result["robot"]["joint_names"] == ["yaw", "shoulder", "elbow"]
    numerical, case2 = rows["Numerical"]["rms_tracking_error"], rows["Case 2"]["rms_tracking_error"]
    print(f"arm3: RMS tracking error numerical {numerical:.4f}, Case 2 {case2:.4f}; card {card.to_dict()['metrics']}")
    # Measured (README, "Your own robot"): 0.076 against 0.069 (1.09×) after 200 epochs (108 s); the bound is 1.5×.
    # After 100 epochs (59 s, test z-MSE 0.020 instead of 0.0063) the same loop tracks at 0.88: it is not a given.
    assert numerical < 0.3
    assert case2 < 1.5 * numerical

    # nop pareto and nop bench on the same robot and models: the trained P̂ is measured, M̂ noted missing.
    _run("-m", "nop.cli", "pareto", "--urdf", str(urdf), "--models", str(models), "--quick", "--out", str(tmp_path / "pareto"))
    pareto = json.loads((tmp_path / "pareto" / "pareto-D200ms.json").read_text())
    assert any(row["predictor"] == "case2" for row in pareto["rows"]) and pareto["robot"]["nv"] == 3
    assert any("arm3_case1.onnx" in note for note in pareto["notes"])
    bench = tmp_path / "bench"
    _run(
        "-m",
        "nop.cli",
        "bench",
        "--urdf",
        str(urdf),
        "--models",
        str(models),
        "--quick",
        "--no-scaling",
        "--no-rollouts",
        "--no-pinocchio",
        "--out",
        str(bench),
    )
    subjects = {row["subject"] for row in json.loads((bench / "bench.json").read_text())["rows"]}
    assert "case2" in subjects and "case1" not in subjects

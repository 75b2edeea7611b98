"""Past one machine: rollout ranges, sharded datasets, the Ray backend, DDP training.

Ray and the DDP run need ``nop[distributed]``; without Ray those tests skip with a
message, except under ``NOP_REQUIRE_DISTRIBUTED=1`` (set by ``make test``), where
a missing Ray fails them.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nop
import nop.dataset.shards
from nop.dataset import ARRAYS

ROOT = Path(__file__).resolve().parents[1]
# 130 pairs of 1 s rollouts: 3 rollouts of 50, 50 and 30 pairs (the last one cut at n).
SMALL = dict(n=130, duration=1.0, seed=5, progress=False)


def require_ray():
    try:
        import ray
    except ImportError:
        if os.environ.get("NOP_REQUIRE_DISTRIBUTED") == "1":
            pytest.fail("Ray is not installed and NOP_REQUIRE_DISTRIBUTED=1: pip install 'nop[distributed]'")
        pytest.skip("Ray is not installed (pip install 'nop[distributed]'); NOP_REQUIRE_DISTRIBUTED=1 makes this a failure")
    return ray


def same(a, b) -> None:
    for k in ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), f"{k} differs"


@pytest.fixture(scope="module")
def eager() -> nop.Dataset:
    return nop.rollouts(**SMALL)


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    return nop.rollouts(**SMALL, out=tmp_path_factory.mktemp("shards") / "run", shard_rollouts=1)


def test_rollout_ranges_concatenate_to_the_whole_run(eager):
    robot, config = nop.Robot.xarm6(), nop.Config.paper_data().replace(duration=1.0)
    options = nop.RolloutOptions(n_pairs=130)
    assert (options.rollout_count(config), options.pairs_per_rollout(config), options.range_pairs(config, 1, 3)) == (3, 50, 80)
    parts = [nop._core.rollouts(robot, config, options, 5, 1, rollout_range=r) for r in [(0, 2), (2, 3)]]
    for k in ARRAYS:
        assert np.concatenate([p[k] for p in parts]).tobytes() == getattr(eager, k).tobytes(), k
    for bad in [(0, 0), (2, 1), (0, 4)]:
        with pytest.raises(nop.ConfigError, match="rollouts"):
            nop._core.rollouts(robot, config, options, 5, 1, rollout_range=bad)


def test_sharded_run_is_the_eager_run_and_reads_lazily(eager, sharded, tmp_path):
    assert isinstance(sharded, nop.ShardedDataset) and len(sharded) == 130
    assert [s["pairs"] for s in sharded.shards] == [50, 50, 30] and [s["rollouts"] for s in sharded.shards] == [[0, 1], [1, 2], [2, 3]]
    opened = nop.Dataset.open(sharded.folder)
    assert opened.metadata["seed"] == 5 and opened.metadata["backend"] == "local" and opened.nv == 6
    same(opened.load(), eager)
    same(opened[40:95], eager.slice(40, 95))  # spans three shards
    same(opened[120:], eager.slice(120, 130))
    assert len(opened[7:7]) == 0
    assert [len(p) for p in opened] == [50, 50, 30]
    assert opened.verify() == 3
    # float32 shards and shard sizes other than one rollout give the same pairs.
    f32 = nop.rollouts(**SMALL, out=tmp_path / "f32", shard_rollouts=2, float32=True)
    assert [s["pairs"] for s in f32.shards] == [100, 30] and f32.manifest["dtype"] == "float32"
    same(f32.load(), nop.rollouts(**SMALL, float32=True))


def test_streaming_to_torch_yields_the_eager_samples(eager, sharded):
    torch = pytest.importorskip("torch")
    for case in (1, 2):
        stream = sharded.to_torch(case)
        assert len(stream) == 130
        ref = eager.to_torch(case)
        got = list(stream)
        assert len(got) == len(ref)
        for j in (0, 49, 50, 129):
            for a, b in zip(got[j], ref[j]):
                assert torch.equal(a, b)
    # Two ranks read disjoint shards that together are all; shuffling permutes, seeded per epoch.
    r0, r1 = sharded.to_torch(2, rank=0, world_size=2), sharded.to_torch(2, rank=1, world_size=2)
    assert sorted(r0.shards() + r1.shards()) == [0, 1, 2] and len(r0) + len(r1) == 130
    s = sharded.to_torch(2, shuffle=True, seed=1)
    first = torch.stack([x[0] for x in s])
    s.set_epoch(1)
    second = torch.stack([x[0] for x in s])
    flat = lambda t: sorted(map(tuple, t.tolist()))  # noqa: E731
    assert flat(first) == flat(second) == flat(torch.as_tensor(eager.measurement, dtype=torch.float32))
    assert not torch.equal(first, second)
    loader = torch.utils.data.DataLoader(sharded.to_torch(2), batch_size=64)
    assert sum(b[0].shape[0] for b in loader) == 130


def test_edited_missing_or_incomplete_shards_are_refused(sharded, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(sharded.folder, folder)
    # A byte flipped inside a shard: same size, so open succeeds, and reading it is refused.
    shard1 = folder / "shard-00001.npz"
    data = bytearray(shard1.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard1.write_bytes(bytes(data))
    ds = nop.Dataset.open(folder)
    same(ds.shard(0), sharded.shard(0))
    with pytest.raises(nop.NopIOError, match="shard-00001.npz.*sha256"):
        ds.shard(1)
    with pytest.raises(nop.NopIOError, match="sha256"):
        ds.load()
    with pytest.raises(nop.NopIOError, match="sha256"):
        ds.verify()
    # A truncated shard is refused at open (its size), a missing one too.
    shard1.write_bytes(bytes(data[:-10]))
    with pytest.raises(nop.NopIOError, match="shard-00001.npz.*bytes"):
        nop.Dataset.open(folder)
    shard1.unlink()
    with pytest.raises(nop.NopIOError, match="shard-00001.npz.*missing"):
        nop.Dataset.open(folder)
    # A manifest that lies about the count; a folder without one (a killed run); not a folder.
    shutil.copy(sharded.folder / "shard-00001.npz", shard1)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["n"] = 131
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(nop.NopIOError, match="131"):
        nop.Dataset.open(folder)
    (folder / "manifest.json").unlink()
    with pytest.raises(nop.NopIOError, match="manifest.json.*incomplete"):
        nop.Dataset.open(folder)
    with pytest.raises(nop.NopIOError, match="no such folder"):
        nop.Dataset.open(tmp_path / "nothing")


def test_a_new_run_removes_the_old_manifest_first_and_refuses_foreign_folders(sharded, tmp_path):
    folder = tmp_path / "again"
    shutil.copytree(sharded.folder, folder)
    writer = nop.dataset.shards.ShardWriter(folder)  # what a run does before its first shard
    # Only the writer's lock is left: no manifest, no old shard.
    assert not (folder / "manifest.json").exists() and [p.name for p in folder.iterdir()] == [nop.dataset.shards.LOCK]
    with pytest.raises(nop.NopIOError, match="not written"):
        writer.finish({}, 3, "float64")
    assert not (folder / "manifest.json").exists()
    writer.release()
    assert not list(folder.iterdir())
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(nop.NopIOError, match="not a nop sharded dataset"):
        nop.rollouts(**SMALL, out=tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]  # no lock left behind
    with pytest.raises(nop.ConfigError, match="shard_rollouts"):
        nop.rollouts(**SMALL, out=tmp_path / "x", shard_rollouts=0)
    with pytest.raises(nop.ConfigError, match="backend"):
        nop.rollouts(**SMALL, backend="dask")


@pytest.fixture(scope="module")
def ray_cluster():
    ray = require_ray()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_a_real_ray_head_passes_the_reachability_check(ray_cluster):
    from nop.dataset.distributed import check_reachable

    check_reachable(ray_cluster.get_runtime_context().gcs_address, timeout=5.0)


def test_ray_is_bit_identical_to_local(ray_cluster, eager, tmp_path):
    in_memory = nop.rollouts(**SMALL, backend="ray", shard_rollouts=1)
    same(in_memory, eager)
    assert in_memory.metadata["backend"] == "ray" and in_memory.metadata["ray"]["tasks"] == 3
    on_disk = nop.rollouts(**SMALL, backend="ray", shard_rollouts=2, out=tmp_path / "ray")
    assert [s["pairs"] for s in on_disk.shards] == [100, 30]
    same(nop.Dataset.open(tmp_path / "ray").load(), eager)


def test_ray_runs_a_urdf_robot_with_a_payload_and_its_model_bit_for_bit(ray_cluster, tmp_path):
    # A robot from a URDF file with a locked joint and a payload as the plant, the
    # unmodified one as the model: both reach the workers as their exact description.
    urdf = ROOT / "python" / "nop" / "data" / "xarm6.urdf"
    model = nop.Robot.from_urdf(urdf, locked_joints={"joint6": 0.3})
    plant = model.with_payload(1.5, [0.0, 0.01, 0.04])
    run = dict(SMALL, robot=plant, model_robot=model)
    local = nop.rollouts(**run)
    ray = nop.rollouts(**run, backend="ray", shard_rollouts=1)
    same(ray, local)
    for key in ("robot", "plant", "model_robot"):
        assert ray.metadata[key] == local.metadata[key], key
    assert ray.metadata["plant"]["modifications"] and ray.metadata["robot"]["locked_joints"] == {"joint6": 0.3}
    same(nop.rollouts(**run, backend="ray", shard_rollouts=2, out=tmp_path / "urdf").load(), local)
    # The pickled robot is its wire text: a text whose dynamics no longer match its hash is refused.
    text = plant.to_wire()
    assert nop.Robot.from_wire(text).dynamics_hash == plant.dynamics_hash
    mass = next(line for line in text.splitlines() if "mass: " in line)
    with pytest.raises(nop.ConfigError, match="dynamics_hash"):
        nop.Robot.from_wire(text.replace(mass, mass.split("mass: ")[0] + "mass: 12.5", 1))


def test_ray_runs_the_unicycle_bit_for_bit(ray_cluster):
    run = dict(n=120, duration=2.0, seed=3, progress=False, system=nop.Unicycle(amplitude=1.5))
    local = nop.rollouts(**run)
    ray = nop.rollouts(**run, backend="ray", shard_rollouts=1)
    assert ray.metadata["ray"]["tasks"] > 1
    same(ray, local)
    assert ray.metadata["system"] == local.metadata["system"]
    with pytest.raises(nop.ConfigError, match="out"):
        nop.rollouts(**run, backend="ray", out="never-written")


def test_cli_rollouts_ray_writes_shards(ray_cluster, eager, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "python"), os.environ.get("PYTHONPATH", "")])}
    cfg = tmp_path / "c.toml"
    nop.Config.paper_data().replace(duration=1.0).save(cfg)
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "nop.cli", "rollouts", "--n", "130", "--seed", "5", "--config", str(cfg), "--out", str(out)]
    r = subprocess.run([*cmd, "--ray", "--shard-rollouts", "1", "--no-progress"], capture_output=True, text=True, env=env, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "3 shards" in r.stdout
    same(nop.Dataset.open(out).load(), eager)


def test_ddp_two_ranks_agree_on_the_final_weights(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnxscript")
    data = tmp_path / "data"
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False, out=data, shard_rollouts=1)
    tiny = ["--width", "8", "--layers", "2", "--modes", "4", "--grid", "50", "--test-n", "0", "--threads", "1", "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(ROOT / "python"), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", str(ROOT / "training" / "train_fno.py")]
    args = ["--case", "2", "--data", str(data), "--out", str(tmp_path / "out"), "--epochs", "2", "--batch-size", "64", *tiny]
    r = subprocess.run([*cmd, *args], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    card = json.loads((tmp_path / "out" / "xarm6_case2.json").read_text())
    t = card["training"]
    assert t["world_size"] == 2 and t["backend"] == "gloo" and t["epochs_run"] == 2
    assert len(t["rank_weights_sha256"]) == 2 and len(set(t["rank_weights_sha256"])) == 1
    assert card["dataset"]["n"] == 300

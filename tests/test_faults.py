"""Faults survived (issue 28): killed runs resumed, full disks, damaged artefacts.

Every test injects a real fault where it can: a SIGKILL of a running process, a
file system that is full (a tmpfs of fixed size, mounted in a private mount
namespace when this process may: root and ``unshare``), a file-size limit
(``RLIMIT_FSIZE``: the kernel refuses the write with EFBIG, no root needed),
bytes flipped or cut off on disk. With ``NOP_FAULTS_REPORT=path.jsonl`` each test
appends what it measured (the faults table of docs/guide/faults.md).
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import nop
import nop.dataset.shards
from nop import cli

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "python"), os.environ.get("PYTHONPATH", "")])}
# 1 s rollouts of 50 pairs, two per shard: 100 pairs (about 2.2 MB) a shard.
RUN = dict(duration=1.0, seed=7, shard_rollouts=2, progress=False)


def report(fault: str, **measured) -> None:
    """Append one measured row to $NOP_FAULTS_REPORT (JSON lines), when set."""
    path = os.environ.get("NOP_FAULTS_REPORT")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"fault": fault, **measured}) + "\n")


def shas(folder: Path) -> list[str]:
    return [s["sha256"] for s in json.loads((folder / "manifest.json").read_text())["shards"]]


def records(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("shard-*.json"))


def wait_for(predicate, proc: subprocess.Popen, seconds: float = 120.0) -> None:
    deadline = time.time() + seconds
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(
                f"the process ended (code {proc.returncode}) before the fault: {proc.stderr.read() if proc.stderr else ''}"
            )
        assert time.time() < deadline, "the fault's moment never came"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def config_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "data.toml"
    nop.Config.paper_data().replace(duration=1.0).save(path)
    return path


def cli_args(config_file: Path, out: Path, n: int) -> list[str]:
    return [
        "rollouts",
        "--n",
        str(n),
        "--seed",
        "7",
        "--config",
        str(config_file),
        "--shard-rollouts",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, config_file) -> Path:
    """An uninterrupted run of 2 000 pairs (20 shards), through the command line."""
    out = tmp_path_factory.mktemp("ref") / "run"
    assert cli.main(cli_args(config_file, out, 2000)) == 0
    return out


def test_a_killed_run_resumes_to_the_uninterrupted_runs_shards(reference, config_file, tmp_path):
    """SIGKILL of `nop rollouts` mid-run; `--resume` keeps what was committed and makes the rest."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "nop.cli", *cli_args(config_file, out, 2000)], env=ENV, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_for(lambda: len(records(out)) >= 5, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    committed = records(out)
    assert proc.returncode == -signal.SIGKILL and 5 <= len(committed) < 20, committed
    assert not (out / "manifest.json").exists()  # nothing claims to be complete
    with pytest.raises(nop.NopIOError, match="manifest.json.*incomplete run, interrupted.*--resume"):
        nop.Dataset.open(out)
    # Without --resume the folder is refused, and saying how to finish it; nothing is removed.
    listing = lambda: sorted(p.name for p in out.iterdir() if not p.name.startswith("."))  # noqa: E731 (not the lock, temporaries)
    before = listing()
    with pytest.raises(nop.NopIOError, match=r"interrupted run .*--resume"):
        nop.rollouts(n=2000, **RUN, out=out)
    assert cli.main(cli_args(config_file, out, 2000)) == 2
    assert listing() == before
    # Another run is refused, naming the field that differs.
    config = nop.Config.load(config_file).for_robot(nop.Robot.xarm6())
    for change, field in ((dict(seed=8), "seed"), (dict(n=2100), "n"), (dict(shard_rollouts=4), "shard_rollouts")):
        with pytest.raises(nop.ConfigError) as e:
            nop.rollouts(**{"n": 2000, **RUN, "config": config, **change}, out=out, resume=True)
        assert e.value.field == field, e.value
    with pytest.raises(nop.ConfigError) as e:
        nop.rollouts(n=2000, **RUN, config=config.replace(noise_std_q=0.02), out=out, resume=True)
    assert e.value.field == "config.noise_std_q"
    with pytest.raises(nop.ConfigError) as e:
        nop.rollouts(n=2000, **RUN, config=config, stride=10, out=out, resume=True)
    assert e.value.field == "options.stride"
    # --resume: the committed shards are kept (not rewritten), the others made; same bytes as the uninterrupted run.
    kept_mtimes = {name: (out / name.replace(".json", ".npz")).stat().st_mtime_ns for name in committed}
    start = time.perf_counter()
    assert cli.main([*cli_args(config_file, out, 2000), "--resume"]) == 0
    resume_s = time.perf_counter() - start
    assert shas(out) == shas(reference)
    assert {name: (out / name.replace(".json", ".npz")).stat().st_mtime_ns for name in committed} == kept_mtimes
    ds = nop.Dataset.open(out)
    assert ds.verify() == 20 and ds.metadata["resumed"][0]["kept_shards"] == len(committed)
    assert ds.metadata["run"]["seed"] == 7 and ds.metadata["run"]["n"] == 2000
    assert sorted(p.name for p in out.iterdir()) == sorted(["manifest.json", *(f"shard-{i:05d}.npz" for i in range(20))])
    # Resuming a finished run returns it as it is.
    again = nop.rollouts(n=2000, **RUN, config=config, out=out, resume=True)
    assert shas(out) == shas(reference) and len(again) == 2000
    report(
        "SIGKILL of nop rollouts (local)",
        where="the process, after >= 5 of 20 shards were committed",
        runs=1,
        survived=shas(out) == shas(reference),
        committed=len(committed),
        shards=20,
        lost_shards=0,
        resume_seconds=round(resume_s, 2),
    )


def test_resume_repairs_damage_and_clears_a_killed_writers_leftovers(reference, config_file, tmp_path):
    """A shard without its record, a bit-flipped shard, a truncated one, a garbled record,
    a killed writer's temporary file and its stale lock: resume makes exactly those again."""
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    (out / "manifest.json").unlink()  # a run killed just before its manifest
    entries = json.loads((reference / "manifest.json").read_text())["shards"]
    config = nop.Config.load(config_file).for_robot(nop.Robot.xarm6())
    identity = nop.dataset.run_identity(
        config,
        nop.RolloutOptions(n_pairs=2000),
        7,
        nop.Robot.xarm6(),
        None,
        False,
        nop.dataset.shard_ranges(nop.RolloutOptions(n_pairs=2000), config, 2),
    )
    (out / "run.json").write_text(json.dumps({"format": "nop-shards-run/1", "identity": identity, "shards": 20, "resumes": []}))
    for i, entry in enumerate(entries[:12]):
        (out / f"shard-{i:05d}.json").write_text(json.dumps(entry))
    # Shards 12..19 are on disk without records (killed between shard and record): made again.
    flipped = bytearray((out / "shard-00003.npz").read_bytes())
    flipped[len(flipped) // 2] ^= 0x10
    (out / "shard-00003.npz").write_bytes(bytes(flipped))
    (out / "shard-00005.npz").write_bytes((reference / "shard-00005.npz").read_bytes()[:-100])
    (out / "shard-00007.json").write_text('{"file": "shard-00007.npz", "sha2')
    (out / ".shard-00012.npz.4194300.0.tmp").write_bytes(b"half a shard")
    (out / nop.dataset.shards.LOCK).write_text(json.dumps({"pid": 4194300, "host": "", "started": 0}))  # a dead pid's
    ds = nop.rollouts(n=2000, **RUN, config=config, out=out, resume=True)
    assert shas(out) == shas(reference) and ds.verify() == 20
    assert ds.metadata["resumed"][0] == {**ds.metadata["resumed"][0], "kept_shards": 9, "damaged_shards": 3}
    assert not list(out.glob(".*"))  # no temporary file, no lock
    report(
        "damaged shards and records, a killed writer's leftovers",
        where="bit flip, truncation, garbled record, temporary file, stale lock",
        runs=1,
        survived=True,
        kept=9,
        made_again=11,
        lost_shards=0,
    )


def _tmpfs_available() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt && umount /mnt"], capture_output=True)
    return probe.returncode == 0


DISK_SCRIPT = r"""
import json, subprocess, sys
import nop
mount, n = sys.argv[1], int(sys.argv[2])
out = mount + "/run"
run = dict(n=n, duration=1.0, seed=7, shard_rollouts=2, progress=False)
result = {}
try:
    nop.rollouts(**run, out=out)
except nop.NopIOError as e:
    result["error"] = str(e)
    result["oserror"] = type(e).__mro__[1].__name__
import os
result["after_error"] = sorted(os.listdir(out))
subprocess.run(["mount", "-o", "remount,size=256m", mount], check=True)  # space freed
try:
    nop.rollouts(**run, out=out)
except nop.NopIOError as e:
    result["without_resume"] = str(e)
ds = nop.rollouts(**run, out=out, resume=True)
result["resumed"] = ds.metadata["resumed"]
result["shas"] = [s["sha256"] for s in ds.shards]
result["verify"] = ds.verify()
result["final"] = sorted(os.listdir(out))
print(json.dumps(result))
"""


@pytest.mark.skipif(
    not _tmpfs_available(), reason="needs root and unshare to mount a tmpfs of fixed size (the EFBIG test below runs anywhere)"
)
def test_a_full_disk_is_a_nop_io_error_then_resumes(tmp_path):
    """ENOSPC on a real tmpfs of 5 MiB in a private mount namespace (gone with the process)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    script = tmp_path / "disk.py"
    script.write_text(DISK_SCRIPT)
    cmd = f"mount -t tmpfs -o size=5m tmpfs {mount} && exec {sys.executable} {script} {mount} 1000"
    r = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert "No space left on device" in result["error"] and f"{mount}/run/" in result["error"], result["error"]
    # No torn file (no temporary left), no manifest; every committed shard has its record.
    left = result["after_error"]
    assert "manifest.json" not in left and not [x for x in left if x.endswith(".tmp")], left
    committed = [x for x in left if x.endswith(".json") and x.startswith("shard-")]
    assert committed and all(c.replace(".json", ".npz") in left for c in committed)
    assert "interrupted run" in result["without_resume"]
    reference = nop.rollouts(n=1000, **RUN, out=tmp_path / "ref")
    assert result["shas"] == [s["sha256"] for s in reference.shards] and result["verify"] == 10
    assert result["final"] == sorted(["manifest.json", *(f"shard-{i:05d}.npz" for i in range(10))])
    report(
        "ENOSPC: dataset on a full tmpfs",
        where="tmpfs of 5 MiB (private mount namespace), then remounted at 256 MiB",
        runs=1,
        survived=True,
        committed_before_full=len(committed),
        shards=10,
        lost_shards=0,
        error=result["error"][:120],
    )


EFBIG_SCRIPT = r"""
import json, os, resource, signal, sys
import nop
out, limit = sys.argv[1], int(sys.argv[2])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write then fails with EFBIG instead of killing the process
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
try:
    nop.rollouts(n=400, duration=1.0, seed=7, shard_rollouts=2, progress=False, out=out)
    print(json.dumps({"error": None}))
except nop.NopIOError as e:
    print(json.dumps({"error": str(e), "is_oserror": isinstance(e, OSError)}))
"""


def test_a_write_the_kernel_refuses_is_a_nop_io_error_then_resumes(tmp_path):
    """RLIMIT_FSIZE of 1 MiB, below a shard's size (no root needed): the kernel fails the first
    shard's write (EFBIG); a later run without the limit resumes the folder."""
    out = tmp_path / "run"
    script = tmp_path / "efbig.py"
    script.write_text(EFBIG_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(out), str(1 << 20)], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["error"] and "File too large" in result["error"] and str(out / "shard-00000.npz") in result["error"], result
    assert result["is_oserror"]
    left = sorted(p.name for p in out.iterdir())
    assert left == ["run.json"], left  # no torn shard, no temporary file, no manifest, no lock
    ds = nop.rollouts(n=400, **RUN, out=out, resume=True)
    assert shas(out) == [s["sha256"] for s in nop.rollouts(n=400, **RUN, out=tmp_path / "ref").shards]
    assert ds.verify() == 4
    report("EFBIG: file-size limit (RLIMIT_FSIZE 1 MiB)", where="the shard write, in the kernel", runs=1, survived=True, lost_shards=0)


# EIO, injected where a failing disk reports it: fsync(2) of the file being written. The shim is
# LD_PRELOADed into the writing process; it fails fsync with EIO for a file whose path contains
# $NOP_EIO_MATCH once $NOP_EIO_AFTER such fsyncs have passed (the temporary file of the atomic
# writer, ".<name>.<pid>.<n>.tmp", contains the name it is written for).
EIO_SHIM = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
static int matches(int fd) {
    static int seen = 0;
    const char *want = getenv("NOP_EIO_MATCH"), *after = getenv("NOP_EIO_AFTER");
    char link[64], target[4096];
    snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
    ssize_t n = readlink(link, target, sizeof target - 1);
    if (!want || n < 0) return 0;
    target[n] = 0;
    if (!strstr(target, want)) return 0;
    return seen++ >= (after ? atoi(after) : 0);
}
int fsync(int fd) {
    if (matches(fd)) { errno = EIO; return -1; }
    return ((int (*)(int))dlsym(RTLD_NEXT, "fsync"))(fd);
}
int fdatasync(int fd) {
    if (matches(fd)) { errno = EIO; return -1; }
    return ((int (*)(int))dlsym(RTLD_NEXT, "fdatasync"))(fd);
}
"""


@pytest.fixture(scope="module")
def eio_shim(tmp_path_factory) -> Path:
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) to build the LD_PRELOAD shim that injects EIO")
    folder = tmp_path_factory.mktemp("eio")
    (folder / "eio.c").write_text(EIO_SHIM)
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-o", str(folder / "eio.so"), str(folder / "eio.c"), "-ldl"], check=True)
    return folder / "eio.so"


def _with_eio(shim: Path, match: str, after: int = 0) -> dict[str, str]:
    return {**ENV, "LD_PRELOAD": str(shim), "NOP_EIO_MATCH": match, "NOP_EIO_AFTER": str(after)}


def test_eio_writing_a_shard_is_a_nop_io_error_then_resumes(eio_shim, reference, config_file, tmp_path):
    """fsync of shard 7 fails with EIO: `nop rollouts` prints one line naming the shard, exits 2,
    leaves no temporary file and no manifest; `--resume` gives the uninterrupted run's 20 sha256."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "nop.cli", *cli_args(config_file, out, 2000)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_with_eio(eio_shim, "shard-00007.npz"), timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "Input/output error" in r.stderr and str(out / "shard-00007.npz") in r.stderr, r.stderr
    left = sorted(p.name for p in out.iterdir())
    assert not [x for x in left if x.endswith(".tmp")] and "manifest.json" not in left, left
    committed = records(out)
    assert committed and "shard-00007.json" not in committed and all((out / c.replace(".json", ".npz")).is_file() for c in committed)
    with pytest.raises(nop.NopIOError, match="manifest.json.*incomplete run, interrupted"):
        nop.Dataset.open(out)
    assert cli.main([*cli_args(config_file, out, 2000), "--resume"]) == 0
    assert shas(out) == shas(reference) and nop.Dataset.open(out).verify() == 20
    report(
        "EIO writing a dataset shard",
        where="fsync of shard-00007.npz (LD_PRELOAD shim), `nop rollouts`",
        runs=1,
        survived=True,
        committed_before=len(committed),
        lost_shards=0,
        error=r.stderr.strip().splitlines()[-1][:140],
    )


EIO_CARD_SCRIPT = r"""
import json, sys
from pathlib import Path
import nop
from nop.config import atomic_write_bytes
from nop.operators.export import write_card
onnx, fields, model, what = Path(sys.argv[1]), json.loads(Path(sys.argv[2]).read_text()), Path(sys.argv[3]).read_bytes(), sys.argv[4]
try:
    write_card(onnx, fields) if what == "card" else atomic_write_bytes(onnx, model)
    print(json.dumps({"error": None}))
except nop.NopIOError as e:
    print(json.dumps({"error": str(e)}))
"""


def test_eio_writing_a_model_or_its_card_is_a_nop_io_error_and_the_old_files_stay(eio_shim, tmp_path):
    """fsync of a card (then of an .onnx) fails with EIO: a NopIOError naming the file; the previous
    card and model are untouched and still load; the same writes afterwards give the bytes a
    write without the fault gives."""
    from nop.operators.export import bundled_model, write_card

    src = bundled_model(2)
    folder = tmp_path / "m"
    folder.mkdir()
    onnx = folder / src.name
    shutil.copy(src, onnx)
    shutil.copy(src.with_suffix(".json"), onnx.with_suffix(".json"))
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    fields = {k: v for k, v in nop.ModelCard.load(src).to_dict().items() if k not in ("format", "io", "onnx_sha256", "card_sha256")}
    fields["name"] = "rewritten"
    (tmp_path / "fields.json").write_text(json.dumps(fields))
    script = tmp_path / "card.py"
    script.write_text(EIO_CARD_SCRIPT)
    errors = {}
    other_model = bundled_model(1)  # other bytes for the .onnx
    for what, path in (("card", onnx.with_suffix(".json")), ("model", onnx)):
        r = subprocess.run(
            [sys.executable, str(script), str(onnx), str(tmp_path / "fields.json"), str(other_model), what],
            capture_output=True,
            text=True,
            env=_with_eio(eio_shim, path.name),
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        errors[what] = json.loads(r.stdout.strip().splitlines()[-1])["error"]
        assert errors[what] and "Input/output error" in errors[what] and str(path) in errors[what], errors
        assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # no temporary file, nothing changed
    assert nop.Operator(onnx).card.to_dict() == nop.ModelCard.load(src).to_dict()
    # Afterwards, without the fault: the bytes of a write that never failed.
    write_card(onnx, fields)
    clean = tmp_path / "clean"
    clean.mkdir()
    shutil.copy(src, clean / src.name)
    write_card(clean / src.name, fields)
    assert onnx.with_suffix(".json").read_bytes() == (clean / src.with_suffix(".json").name).read_bytes()
    assert nop.Operator(onnx).card.name == "rewritten"
    report(
        "EIO writing a model card or an ONNX model",
        where="fsync of the card, then of the .onnx (LD_PRELOAD shim)",
        runs=2,
        survived=True,
        old_files_unchanged=True,
        error=errors["card"][:140],
    )


def test_eio_writing_a_result_is_a_nop_io_error_and_the_rerun_gives_the_same_numbers(eio_shim, tmp_path):
    """fsync of `nop demo`'s results.json fails with EIO: one line naming it, exit 2, no temporary
    file, no results.json (nor table.md, written after it); the same command again writes the
    numbers of a run that never failed (the closed loops are deterministic; wall times are not)."""
    demo = [sys.executable, "-m", "nop.cli", "demo", "--duration", "1.5", "--out"]
    r = subprocess.run([*demo, str(tmp_path / "run")], capture_output=True, text=True, env=_with_eio(eio_shim, "results.json"), timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "Input/output error" in r.stderr and str(tmp_path / "run" / "results.json") in r.stderr, r.stderr
    left = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert "results.json" not in left and "table.md" not in left and not [x for x in left if x.endswith(".tmp")], left
    numbers = {}
    for name in ("run", "clean"):
        r2 = subprocess.run([*demo, str(tmp_path / name)], capture_output=True, text=True, env=ENV, timeout=300)
        assert r2.returncode == 0, r2.stderr
        rows = json.loads((tmp_path / name / "results.json").read_text())["rows"]
        numbers[name] = [{k: v for k, v in row.items() if k.startswith("rms_") or k == "samples"} for row in rows]
    assert numbers["run"] == numbers["clean"] and numbers["run"]
    report(
        "EIO writing a result",
        where="fsync of `nop demo`'s results.json (LD_PRELOAD shim)",
        runs=1,
        survived=True,
        rerun_numbers_equal=True,
        error=r.stderr.strip().splitlines()[-1][:140],
    )


def test_damaged_manifests_are_refused_naming_the_file(reference, tmp_path):
    """A bit flip anywhere in a manifest, or a truncation: a NopIOError naming it, never a wrong figure."""
    data = (reference / "manifest.json").read_bytes()
    folder = tmp_path / "copy"
    shutil.copytree(reference, folder)
    path = folder / "manifest.json"
    positions = range(0, len(data), max(1, len(data) // 400))
    refused = 0
    for pos in positions:
        flipped = bytearray(data)
        flipped[pos] ^= 0x04
        path.write_bytes(bytes(flipped))
        with pytest.raises(nop.NopIOError) as e:
            nop.Dataset.open(folder)
        assert "manifest.json" in str(e.value) or "shard-" in str(e.value)
        refused += 1
    for cut in (1, len(data) // 2, len(data) - 1):
        path.write_bytes(data[:cut])
        with pytest.raises(nop.NopIOError, match="manifest.json"):
            nop.Dataset.open(folder)
    path.write_bytes(data)
    assert nop.Dataset.open(folder).verify() == 20
    report("bit-flipped or truncated manifest", where="manifest.json", runs=refused + 3, survived=True, wrong_numbers=0)


def test_a_manifest_whose_digest_key_is_damaged_is_refused(reference, tmp_path):
    """The flip that renames "digest" (to "digesp") leaves valid JSON without a digest: refused too
    (it once passed as a manifest from before digests, whatever its content said)."""
    folder = tmp_path / "copy"
    shutil.copytree(reference, folder)
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["digesp"] = manifest.pop("digest")
    path.write_text(json.dumps(manifest))
    with pytest.raises(nop.NopIOError, match="manifest.json.*no digest"):
        nop.Dataset.open(folder)


# --- training (training/train_fno.py) ---------------------------------------------------------

# --max-minutes 0: no time budget. The shipped recipe's (34 min) makes the learning rate after warm-up
# follow the wall clock, and no two runs, interrupted or not, are then bit-identical.
TRAIN_TINY = [
    "--width",
    "8",
    "--layers",
    "2",
    "--modes",
    "4",
    "--grid",
    "50",
    "--test-n",
    "0",
    "--quiet",
    "--threads",
    "1",
    "--max-minutes",
    "0",
]


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


@pytest.fixture(scope="module")
def training(tmp_path_factory):
    """Tiny data and an uninterrupted 5-epoch run (batch 8: about 30 steps an epoch)."""
    pytest.importorskip("torch")
    folder = tmp_path_factory.mktemp("training")
    data = folder / "data.npz"
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False).save(data)
    args = ["--case", "2", "--data", str(data), "--epochs", "5", "--batch-size", "8", *TRAIN_TINY]
    train = _train_module()
    assert train.main([*args, "--out", str(folder / "ref"), "--no-export"]) == 0
    return train, args, folder / "ref" / "xarm6_case2.ckpt"


def test_training_killed_mid_epoch_resumes_to_the_uninterrupted_weights(training, tmp_path):
    """SIGKILL of train_fno.py half-way through an epoch; --resume continues from the last
    checkpoint and ends with the uninterrupted run's weights, bit for bit; the card says so."""
    import torch

    train, args, ref_ckpt = training
    out = tmp_path / "run"
    ckpt = out / "xarm6_case2.ckpt"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "training" / "train_fno.py"), *args, "--out", str(out), "--no-export"],
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(ckpt.exists, proc)
        first = time.time()
        wait_for(lambda: train.read_checkpoint(ckpt)["epoch"] >= 1, proc)
        epoch_s = time.time() - first
        time.sleep(epoch_s / 2)  # half-way through the next epoch
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    at_kill = train.read_checkpoint(ckpt)  # the last checkpoint is whole
    assert 1 <= at_kill["epoch"] < 4, at_kill["epoch"]
    export = __import__("importlib.util").util.find_spec("onnxscript") is not None
    assert train.main([*args, "--out", str(out), "--resume", *([] if export else ["--no-export"])]) == 0
    got, want = train.read_checkpoint(ckpt), train.read_checkpoint(ref_ckpt)
    equal = {part: all(torch.equal(got[part][k], want[part][k]) for k in want[part]) for part in ("model", "best_state")}
    assert all(equal.values()), equal
    strip = lambda h: [{k: v for k, v in e.items() if k != "seconds"} for e in h]  # noqa: E731
    assert strip(got["history"]) == strip(want["history"])
    assert [r["from_epoch"] for r in got["resumes"]] == [at_kill["epoch"] + 1]
    if export:
        card = nop.ModelCard.load(out / "xarm6_case2.onnx").to_dict()
        assert card["training"]["resumes"] == got["resumes"] and card["training"]["recipe"]["resume"] is True
    # Another recipe is refused, naming the option.
    with pytest.raises(nop.ConfigError) as e:
        train.main([*[a if a != "8" else "16" for a in args], "--out", str(out), "--resume", "--no-export"])
    assert e.value.field == "batch_size"
    report(
        "SIGKILL of train_fno.py mid-epoch",
        where=f"half-way through epoch {at_kill['epoch'] + 2} of 5 (epoch {epoch_s:.2f} s)",
        runs=1,
        survived=True,
        lost="the epoch in flight (made again)",
        final_weights_equal=all(equal.values()),
    )


WRITER_SCRIPT = r"""
import argparse, sys, torch
import nop.train.fno as t
model = torch.nn.Linear(1500, 1500)
opt = torch.optim.Adam(model.parameters())
class Cfg:
    def to_dict(self): return {}
progress = t.Progress()
print("writing", flush=True)
for epoch in range(10**6):
    with torch.no_grad():
        model.weight.fill_(float(epoch))
    t.save_checkpoint(t.Path(sys.argv[2]), model, opt, epoch, progress, argparse.Namespace(), Cfg())
"""


def test_a_kill_during_a_checkpoint_write_leaves_the_previous_one_readable(training, tmp_path):
    """SIGKILL at random moments of a loop writing a 9 MB checkpoint: the file on disk is
    always a whole checkpoint (its digest verifies), of an epoch the writer had reached."""
    import random

    train, _, _ = training
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT)
    path = tmp_path / "big.ckpt"
    rng = random.Random(28)
    kills, epochs = 0, []
    for _ in range(3):
        proc = subprocess.Popen(
            [sys.executable, str(script), str(ROOT / "training" / "train_fno.py"), str(path)], env=ENV, stdout=subprocess.PIPE, text=True
        )
        try:
            assert proc.stdout.readline().strip() == "writing"
            time.sleep(rng.uniform(0.2, 1.0))
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        kills += 1
        if path.exists():
            ck = train.read_checkpoint(path)  # a NopIOError if torn
            assert bool((ck["model"]["weight"] == float(ck["epoch"])).all())
            epochs.append(ck["epoch"])
    assert epochs, "no checkpoint was ever completed"
    # A kill mid-write leaves the writer's temporary file; the next run (train()) removes it.
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert train.remove_stale_temporaries(path) == len(leftovers)
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    report(
        "SIGKILL during checkpoint writes",
        where="random moments of a loop of 9 MB atomic writes",
        runs=kills,
        survived=True,
        last_epochs=epochs,
        temporaries_left_by_kills=len(leftovers),
        temporaries_after_cleanup=0,
    )


def test_damaged_checkpoints_are_nop_io_errors_never_wrong_weights(training, tmp_path):
    """Bytes flipped all over a checkpoint, and truncations: a NopIOError naming the file, or
    (a flip in zip padding) the very same contents: never a model with a wrong number."""
    train, _, ref_ckpt = training
    data = ref_ckpt.read_bytes()
    want = train.read_checkpoint(ref_ckpt)["digest"]
    path = tmp_path / "damaged.ckpt"
    refused = same = 0
    step = max(1, len(data) // 300)
    for pos in range(0, len(data), step):
        flipped = bytearray(data)
        flipped[pos] ^= 0x01
        path.write_bytes(bytes(flipped))
        try:
            ck = train.read_checkpoint(path)
        except nop.NopIOError as e:
            assert str(path) in str(e)
            refused += 1
            continue
        assert train.checkpoint_digest(ck) == want, f"a flip at byte {pos} was read as other contents"
        same += 1
    for cut in (0, 100, len(data) // 2, len(data) - 1):
        path.write_bytes(data[:cut])
        with pytest.raises(nop.NopIOError, match="damaged.ckpt"):
            train.read_checkpoint(path)
    assert refused > 0
    # A checkpoint of the script's command line: one line and exit code 2, not a traceback.
    out = tmp_path / "cli"
    out.mkdir()
    (out / "xarm6_case2.ckpt").write_bytes(data[: len(data) // 2])
    _, args, _ = training
    r = subprocess.run(
        [sys.executable, str(ROOT / "training" / "train_fno.py"), *args, "--out", str(out), "--resume", "--no-export"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    assert r.returncode == 2 and "xarm6_case2.ckpt" in r.stderr and "Traceback" not in r.stderr, r.stderr
    report(
        "bit-flipped or truncated checkpoint",
        where="every byte position / 300 and 4 cuts",
        runs=refused + same + 4,
        survived=True,
        refused=refused + 4,
        unchanged_contents=same,
        wrong_numbers=0,
    )


# --- damaged artefacts: datasets, ONNX, cards; byte-edit fuzzing of shards and checkpoints ---------


def _positions(size: int, count: int) -> range:
    return range(0, size, max(1, size // count))


def test_damaged_datasets_and_onnx_files_are_refused_never_read_wrong(tmp_path):
    """Single-bit flips across a Dataset.save file (the zip's CRC-32s) and an exported ONNX
    file (the card's onnx_sha256): a typed error naming the file, or the same contents."""
    import numpy as np

    from nop.dataset import ARRAYS
    from nop.operators.export import bundled_model

    ds = nop.rollouts(n=60, duration=1.0, seed=1, progress=False)
    path = ds.save(tmp_path / "pairs.npz")
    data = path.read_bytes()
    refused = same = 0
    for pos in _positions(len(data), 300):
        flipped = bytearray(data)
        flipped[pos] ^= 0x01
        path.write_bytes(bytes(flipped))
        try:
            got = nop.Dataset.load(path)
        except nop.NopIOError as e:
            assert str(path) in str(e)
            refused += 1
            continue
        assert all(np.array_equal(getattr(got, a), getattr(ds, a)) for a in ARRAYS) and got.metadata == ds.metadata, pos
        same += 1
    for cut in (0, 22, len(data) // 2, len(data) - 1):
        path.write_bytes(data[:cut])
        with pytest.raises(nop.NopIOError, match="pairs.npz"):
            nop.Dataset.load(path)
    assert refused > 0
    report(
        "bit-flipped or truncated .npz dataset",
        where="Dataset.save file",
        runs=refused + same + 4,
        refused=refused + 4,
        unchanged_contents=same,
        wrong_numbers=0,
    )
    src = bundled_model(2)
    onnx = tmp_path / src.name
    shutil.copy(src.with_suffix(".json"), onnx.with_suffix(".json"))
    model = src.read_bytes()
    flips = 0
    for pos in _positions(len(model), 40):
        flipped = bytearray(model)
        flipped[pos] ^= 0x01
        onnx.write_bytes(bytes(flipped))
        with pytest.raises(nop.ModelError, match=f"{onnx}.*sha256"):
            nop.Operator(onnx)
        flips += 1
    onnx.write_bytes(model[: len(model) // 3])
    with pytest.raises(nop.ModelError, match=str(onnx)):
        nop.Operator(onnx)
    report("bit-flipped or truncated ONNX model", where="xarm6_case2.onnx copy", runs=flips + 1, refused=flips + 1, wrong_numbers=0)


def test_damaged_model_cards_are_model_errors_never_another_card(tmp_path):
    """Single-byte flips (four bit masks) at 250 spread positions of a sealed model card: each is
    a ModelError naming the card, or the very same card (a flip the JSON's values do not see):
    never another valid card. Before the seal (card_sha256), 98 of 201 flips loaded as other cards."""
    from nop.operators.export import bundled_model

    src = bundled_model(2)
    onnx = tmp_path / src.name
    shutil.copy(src, onnx)
    card = onnx.with_suffix(".json")
    text = src.with_suffix(".json").read_bytes()
    base = nop.ModelCard.load(src).to_dict()
    refused = same = by_seal = 0
    for pos in _positions(len(text), 250):
        for mask in (0x01, 0x04, 0x20, 0x80):
            flipped = bytearray(text)
            flipped[pos] ^= mask
            card.write_bytes(bytes(flipped))
            try:
                got = nop.Operator(onnx).card.to_dict()
            except nop.NopError as e:
                assert isinstance(e, (nop.ModelError, nop.NopIOError)) and str(card) in str(e), e
                by_seal += "card_sha256" in str(e)
                refused += 1
                continue
            assert got == base, f"a flip of byte {pos} (mask {mask:#04x}) loaded as another card"
            same += 1
    assert refused > 0 and by_seal > 0
    report(
        "bit-flipped model card",
        where="xarm6_case2.json copy, 4 masks at each of 250 positions",
        runs=refused + same,
        refused=refused,
        refused_by_the_seal=by_seal,
        unchanged_contents=same,
        loaded_as_another_card=0,
    )


def test_an_edited_card_is_refused_until_resealed(tmp_path):
    """A card edited by hand: a ModelError naming the card, saying it was edited or damaged and how
    to re-seal it; `nop card reseal PATH` seals it (its fields checked first), and it loads as edited."""
    from nop.operators.export import bundled_model

    src = bundled_model(2)
    onnx = tmp_path / src.name
    shutil.copy(src, onnx)
    card = onnx.with_suffix(".json")
    edited = json.loads(src.with_suffix(".json").read_text())
    edited["name"] = "my edit"
    card.write_text(json.dumps(edited, indent=1))
    with pytest.raises(nop.ModelError, match=r"edited or damaged.*nop card reseal") as e:
        nop.Operator(onnx)
    assert str(card) in str(e.value)
    del edited["card_sha256"]
    card.write_text(json.dumps(edited))
    with pytest.raises(nop.ModelError, match=r"has no 'card_sha256'.*nop card reseal"):
        nop.ModelCard.load(onnx)
    assert cli.main(["card", "reseal", str(card)]) == 0
    assert nop.Operator(onnx).card.name == "my edit"
    # A card whose fields are refused is not sealed: one line, exit 2, the file untouched.
    edited["case"] = 7
    card.write_text(json.dumps(edited))
    assert cli.main(["card", "reseal", str(onnx)]) == 2
    assert json.loads(card.read_text()) == edited
    # Re-writing a card from an old one's fields (scripts/reexport_models.py) replaces its seal.
    fields = {k: v for k, v in nop.ModelCard.load(src).to_dict().items() if k not in ("format", "io", "onnx_sha256")}
    written = nop.ModelCard.write(onnx, {**fields, "card_sha256": "0" * 64})
    assert written.to_dict()["card_sha256"] != "0" * 64 and nop.ModelCard.load(onnx).to_dict() == written.to_dict()


hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ = settings(
    max_examples=int(os.environ.get("NOP_FUZZ_EXAMPLES", "60")),
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    database=None,
)
EDITS = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4)
CUT = st.none() | st.floats(0, 1, exclude_max=True)
_FUZZ_CACHE: dict = {}


def _edit(data: bytes, edits, cut) -> bytes:
    out = bytearray(data)
    for where, mask in edits:
        out[int(where * len(out))] ^= mask
    return bytes(out[: int(cut * len(out))] if cut is not None else out)


@FUZZ
@given(edits=EDITS, cut=CUT, shard=st.integers(0, 2))
def test_any_edited_shard_is_a_nop_io_error(tmp_path_factory, edits, cut, shard):
    """Bytes of a shard flipped (1 to 4 of them) or cut: opening or reading is a NopIOError naming it."""
    if "sharded" not in _FUZZ_CACHE:
        _FUZZ_CACHE["sharded"] = nop.rollouts(
            n=150, duration=1.0, seed=3, shard_rollouts=1, progress=False, out=tmp_path_factory.mktemp("base") / "ds"
        )
    base = _FUZZ_CACHE["sharded"].folder
    folder = tmp_path_factory.mktemp("edited") / "ds"
    shutil.copytree(base, folder)
    path = folder / f"shard-{shard:05d}.npz"
    original = path.read_bytes()
    edited = _edit(original, edits, cut)
    path.write_bytes(edited)
    if edited == original:  # two edits that cancel
        assert nop.Dataset.open(folder).verify() == 3
        return
    with pytest.raises(nop.NopIOError, match=path.name):
        nop.Dataset.open(folder).load()


@FUZZ
@given(edits=EDITS, cut=CUT)
def test_any_edited_checkpoint_is_a_nop_io_error_or_the_same(training, tmp_path_factory, edits, cut):
    """Bytes of a checkpoint flipped or cut: a NopIOError naming it, or (zip padding) the same contents."""
    train, _, ref_ckpt = training
    if "ckpt" not in _FUZZ_CACHE:
        _FUZZ_CACHE["ckpt"] = (ref_ckpt.read_bytes(), train.read_checkpoint(ref_ckpt)["digest"])
    data, digest = _FUZZ_CACHE["ckpt"]
    path = tmp_path_factory.mktemp("ckpt") / "edited.ckpt"
    path.write_bytes(_edit(data, edits, cut))
    try:
        ck = train.read_checkpoint(path)
    except nop.NopIOError as e:
        assert str(path) in str(e)
        return
    assert train.checkpoint_digest(ck) == digest


# --- Ray: a worker killed by pid, the driver killed --------------------------------------------


def _processes() -> dict[int, str]:
    """pid → the first word of its command line (Ray names a busy worker ``ray::<task>``)."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    out[int(entry)] = f.read().split(b"\0")[0].decode(errors="replace")
            except OSError:
                pass
    return out


@pytest.fixture(scope="module")
def ray_cluster():
    try:
        import ray
    except ImportError:
        if os.environ.get("NOP_REQUIRE_DISTRIBUTED") == "1":  # make test
            pytest.fail("Ray is not installed and NOP_REQUIRE_DISTRIBUTED=1: pip install 'nop[distributed]'")
        pytest.skip("Ray is not installed (pip install 'nop[distributed]')")
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_a_ray_worker_killed_mid_task_is_retried_with_the_same_bytes(ray_cluster, reference, config_file, tmp_path):
    """SIGKILL, by pid, of the worker process running a rollouts task: Ray runs the task again
    (`nop.dataset.distributed.RETRIES`) and the run's shards are the local uninterrupted run's."""
    import threading

    config = nop.Config.load(config_file).for_robot(nop.Robot.xarm6())
    killed: list[int] = []
    done = threading.Event()

    def killer() -> None:
        while not done.is_set() and not killed:
            for pid, title in _processes().items():
                if title.startswith("ray::generate_range"):
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.01)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    start = time.perf_counter()
    try:
        ds = nop.rollouts(n=2000, **RUN, config=config, backend="ray", out=tmp_path / "ray")
    finally:
        done.set()
        thread.join()
    wall = time.perf_counter() - start
    assert killed, "no worker was seen running a task"
    assert shas(tmp_path / "ray") == shas(reference) and ds.verify() == 20
    report(
        "SIGKILL of a Ray worker mid-task",
        where=f"worker pid {killed[0]} running generate_range (local cluster, 2 CPUs)",
        runs=1,
        survived=True,
        lost_shards=0,
        wall_seconds=round(wall, 2),
    )


def test_a_killed_ray_driver_resumes(ray_cluster, reference, config_file, tmp_path):
    """SIGKILL of `nop rollouts --ray ADDRESS` (a driver on the cluster) mid-run; the same command
    with --resume (here from this process) keeps the driver's shards and finishes the run."""
    out = tmp_path / "ray"
    address = ray_cluster.get_runtime_context().gcs_address
    proc = subprocess.Popen(
        [sys.executable, "-m", "nop.cli", *cli_args(config_file, out, 2000), "--ray", address], env=ENV, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_for(lambda: len(records(out)) >= 3, proc, seconds=180)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    committed = records(out)
    assert 3 <= len(committed) < 20 and not (out / "manifest.json").exists(), committed
    config = nop.Config.load(config_file).for_robot(nop.Robot.xarm6())
    ds = nop.rollouts(n=2000, **RUN, config=config, backend="ray", out=out, resume=True)
    assert shas(out) == shas(reference) and ds.verify() == 20
    assert ds.metadata["resumed"][0]["kept_shards"] == len(committed) and ds.metadata["backend"] == "ray"
    report(
        "SIGKILL of the Ray driver",
        where=f"nop rollouts --ray, after {len(committed)} of 20 shards",
        runs=1,
        survived=True,
        committed=len(committed),
        lost_shards=0,
    )


# --- soak: 100 000 pairs, killed and resumed, local then Ray (NOP_FAULTS_SOAK=1) ----------------


@pytest.mark.skipif(os.environ.get("NOP_FAULTS_SOAK") != "1", reason="a soak run of minutes: NOP_FAULTS_SOAK=1")
def test_soak_100k_pairs_killed_and_resumed_local_then_ray(tmp_path):
    """The paper's data config, 100 000 pairs in 50 shards: an uninterrupted run; the CLI killed
    half-way and resumed; the Ray driver killed half-way and resumed with a worker killed too."""
    import hashlib
    import threading

    base = ["rollouts", "--n", "100000", "--seed", "28", "--no-progress"]
    t0 = time.perf_counter()
    assert cli.main([*base, "--out", str(tmp_path / "ref")]) == 0
    ref_s = time.perf_counter() - t0
    want = shas(tmp_path / "ref")
    rows = {}
    for name, extra in (("local", []), ("ray", ["--ray"])):
        out = tmp_path / name
        cmd = [sys.executable, "-m", "nop.cli", *base, "--out", str(out), *extra]
        proc = subprocess.Popen(cmd, env=ENV, stderr=subprocess.PIPE, text=True)
        try:
            wait_for(lambda out=out: len(records(out)) >= 25, proc, seconds=1800)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        committed = len(records(out))
        killed: list[int] = []
        stop = threading.Event()

        def killer(stop=stop, killed=killed, on=name == "ray") -> None:
            while on and not stop.is_set() and not killed:
                for pid, title in _processes().items():
                    if title.startswith("ray::generate_range"):
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)
                        return
                time.sleep(0.05)

        thread = threading.Thread(target=killer, daemon=True)
        thread.start()
        t0 = time.perf_counter()
        try:
            assert cli.main([*base, "--out", str(out), *extra, "--resume"]) == 0
        finally:
            stop.set()
            thread.join()
        got = shas(out)
        assert got == want, name
        rows[name] = {"committed_at_kill": committed, "workers_killed": len(killed), "resume_seconds": round(time.perf_counter() - t0, 1)}
    digest = hashlib.sha256("".join(want).encode()).hexdigest()
    report(
        "soak: 100 000 pairs killed at 50 % and resumed",
        runs=2,
        survived=True,
        shards=len(want),
        shas_digest=digest,
        reference_seconds=round(ref_s, 1),
        **rows,
    )


def _children(pid: int) -> list[int]:
    """The processes whose parent is `pid`."""
    out = []
    for p in _processes():
        try:
            with open(f"/proc/{p}/stat") as f:
                if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(p)
        except (OSError, ValueError, IndexError):
            pass
    return out


def _local_rank(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/environ", "rb") as f:
            env = dict(e.split(b"=", 1) for e in f.read().split(b"\0") if b"=" in e)
        return env.get(b"LOCAL_RANK", b"").decode() or None
    except OSError:
        return None


@pytest.mark.skipif(os.environ.get("NOP_FAULTS_SOAK") != "1", reason="three torchrun runs (138 s on 2 cores): NOP_FAULTS_SOAK=1")
def test_a_killed_ddp_rank_restarted_with_resume_ends_with_the_uninterrupted_weights(training, tmp_path):
    """torchrun with 2 ranks (gloo, CPU): rank 1 SIGKILLed mid-epoch takes the run down (torchrun
    stops rank 0); the same torchrun command with --resume ends with the uninterrupted 2-rank
    run's weights, bit for bit."""
    import torch

    train, _, _ = training
    data = tmp_path / "data"
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False, out=data, shard_rollouts=1)
    env = {**ENV, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", str(ROOT / "training" / "train_fno.py")]
    args = ["--case", "2", "--data", str(data), "--epochs", "6", "--batch-size", "8", *TRAIN_TINY, "--no-export"]
    r = subprocess.run([*cmd, *args, "--out", str(tmp_path / "ref")], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    ckpt = tmp_path / "run" / "xarm6_case2.ckpt"
    proc = subprocess.Popen(
        [*cmd, *args, "--out", str(tmp_path / "run")], env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
    )
    try:
        wait_for(lambda: ckpt.exists() and train.read_checkpoint(ckpt)["epoch"] >= 1, proc, seconds=300)
        ranks = {_local_rank(p): p for p in _children(proc.pid)}
        os.kill(ranks["1"], signal.SIGKILL)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0
    at_kill = train.read_checkpoint(ckpt)["epoch"]
    r = subprocess.run([*cmd, *args, "--out", str(tmp_path / "run"), "--resume"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    got, want = train.read_checkpoint(ckpt), train.read_checkpoint(tmp_path / "ref" / "xarm6_case2.ckpt")
    equal = all(torch.equal(got["model"][k], want["model"][k]) for k in want["model"])
    assert equal and [x["from_epoch"] for x in got["resumes"]] == [at_kill + 1]
    report(
        "SIGKILL of DDP rank 1 (torchrun, 2 ranks, gloo)",
        where=f"after the checkpoint of epoch {at_kill + 1} of 6",
        runs=1,
        survived=True,
        final_weights_equal=equal,
    )


TRAIN_DISK_SCRIPT = r"""
set -u
mount -t tmpfs -o size="$SIZE" tmpfs "$DISK"
"$PY" "$TRAIN" "$@" --out "$DISK/out" 2> "$T/err1"; echo $? > "$T/rc1"
ls -a "$DISK/out" > "$T/ls1"
cp "$DISK/out/xarm6_case2.ckpt" "$T/at_full.ckpt" 2>/dev/null
mount -o remount,size=64m "$DISK"
"$PY" "$TRAIN" "$@" --out "$DISK/out" --resume 2> "$T/err2"; echo $? > "$T/rc2"
cp "$DISK/out/xarm6_case2.ckpt" "$T/final.ckpt"
"""


@pytest.mark.skipif(not _tmpfs_available(), reason="needs root and unshare to mount a tmpfs of fixed size")
def test_training_on_a_disk_that_fills_stops_with_the_last_checkpoint_whole_and_resumes(training, tmp_path):
    """--out on a tmpfs with room for one checkpoint and a half: the second checkpoint write
    (its temporary file beside the first) hits ENOSPC; the run stops with one line naming the
    file, the first checkpoint whole; space freed, --resume ends with the uninterrupted weights."""
    import torch

    train, args, ref_ckpt = training
    size = ref_ckpt.stat().st_size
    disk = tmp_path / "disk"
    disk.mkdir()
    env = {**ENV, "SIZE": f"{-(-3 * size // 2 // 4096) * 4}k", "DISK": str(disk), "T": str(tmp_path), "PY": sys.executable}
    env["TRAIN"] = str(ROOT / "training" / "train_fno.py")
    r = subprocess.run(
        ["unshare", "-m", "sh", "-c", TRAIN_DISK_SCRIPT, "sh", *args, "--no-export"], env=env, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    err1 = (tmp_path / "err1").read_text()
    assert (tmp_path / "rc1").read_text().strip() == "2", err1
    assert "No space left on device" in err1 and "xarm6_case2.ckpt" in err1 and "Traceback" not in err1, err1
    assert not [x for x in (tmp_path / "ls1").read_text().split() if x.endswith(".tmp")]  # no torn file
    at_full = train.read_checkpoint(tmp_path / "at_full.ckpt")
    assert (tmp_path / "rc2").read_text().strip() == "0", (tmp_path / "err2").read_text()
    got, want = train.read_checkpoint(tmp_path / "final.ckpt"), train.read_checkpoint(ref_ckpt)
    equal = all(torch.equal(got["model"][k], want["model"][k]) for k in want["model"])
    assert equal and [x["from_epoch"] for x in got["resumes"]] == [at_full["epoch"] + 1]
    report(
        "ENOSPC: training checkpoint on a full tmpfs",
        where=f"tmpfs of {env['SIZE']} (1.5 checkpoints), then remounted at 64 MiB",
        runs=1,
        survived=True,
        last_whole_epoch=at_full["epoch"] + 1,
        final_weights_equal=equal,
        error=err1.strip().splitlines()[-1][:140],
    )


def test_resuming_a_finished_run_verifies_it_and_repairs_what_is_damaged(tmp_path):
    """resume=True on a finished folder: returned as it is when all verifies; a flipped shard and
    an edited manifest are made again (the manifest with its digest); a manifest of another
    run, or one without the run's identity, is refused."""
    out = tmp_path / "run"
    first = nop.rollouts(n=400, **RUN, out=out)
    want = shas(out)
    manifest = (out / "manifest.json").read_bytes()
    assert nop.rollouts(n=400, **RUN, out=out, resume=True).metadata.get("resumed") is None
    assert (out / "manifest.json").read_bytes() == manifest  # untouched
    shard = bytearray((out / "shard-00002.npz").read_bytes())
    shard[-200] ^= 0x80
    (out / "shard-00002.npz").write_bytes(bytes(shard))
    edited = json.loads(manifest)
    edited["metadata"]["wall_seconds"] = 0.5
    (out / "manifest.json").write_text(json.dumps(edited))
    with pytest.raises(nop.NopIOError, match="digest"):
        nop.Dataset.open(out)
    again = nop.rollouts(n=400, **RUN, out=out, resume=True)
    assert shas(out) == want and again.verify() == len(first.shards)
    resumed = again.metadata["resumed"][0]
    assert (resumed["kept_shards"], resumed["kept_pairs"], resumed["damaged_shards"]) == (3, 300, 1)
    with pytest.raises(nop.ConfigError) as e:
        nop.rollouts(n=400, **{**RUN, "seed": 1}, out=out, resume=True)
    assert e.value.field == "seed"
    edited = json.loads((out / "manifest.json").read_text())
    edited["metadata"] = "garbage"
    (out / "manifest.json").write_text(json.dumps(edited))
    with pytest.raises(nop.NopIOError, match="manifest.json.*run identity"):
        nop.rollouts(n=400, **RUN, out=out, resume=True)
    with pytest.raises(nop.ConfigError) as e:
        nop.rollouts(n=400, resume=True)
    assert e.value.field == "resume"
    assert cli.main(["rollouts", "--n", "60", "--out", str(tmp_path / "x.npz"), "--resume"]) == 2

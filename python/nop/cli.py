"""The `nop` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from nop.arguments import Parser, lock_argument, locks, non_negative_float, non_negative_int, positive_float, positive_int, seed, threads


def _info(args: argparse.Namespace) -> int:
    import nop

    robot = _robot(args)
    print(f"nop {nop.__version__}: {robot!r}")
    for warning in robot.warnings:
        print(f"note: {warning}")
    q = np.zeros(robot.nv)
    print("gravity torques at q = 0 (N·m):", np.array2string(robot.gravity(q), precision=4))
    print("mass matrix diagonal at q = 0 (kg·m²):", np.array2string(np.diag(robot.crba(q)), precision=4))
    try:
        ort = nop.runtime_info()
        print(f"ONNX Runtime {ort['version']}: {ort['library']}")
    except nop.RuntimeLibraryError as e:
        print(f"ONNX Runtime: not available ({e})")
    from nop.operators.export import bundled_model

    for case in (1, 2):
        card = nop.ModelCard.load(bundled_model(case)).to_dict()
        arch = card["architecture"]
        print(
            f"bundled case-{case} model: {bundled_model(case).name} (grid {arch['grid']}, width {arch['width']}, "
            f"{arch['modes']} modes; test relative L2 {card['metrics']['test']['relative_l2']:.2%})"
        )
    return 0


def _robot_arguments(p: argparse.ArgumentParser, models: bool = True) -> None:
    """--urdf PATH or --robot xarm6 (the default); --models DIR."""
    which = p.add_mutually_exclusive_group()
    which.add_argument("--urdf", default=None, metavar="PATH", help="your robot's URDF instead of the bundled xArm6")
    which.add_argument("--robot", choices=("xarm6",), default=None, help="a bundled robot (default xarm6)")
    if models:
        p.add_argument(
            "--models",
            default=None,
            metavar="DIR",
            help="trained operators DIR/<robot>_case{1,2}.onnx (train_fno.py's names; default the bundled xArm6 models)",
        )
    p.add_argument(
        "--lock",
        action="append",
        default=[],
        type=lock_argument,
        metavar="NAME[=VALUE]",
        help="hold joint NAME of --urdf fixed at VALUE rad or m (default 0), as Pinocchio's buildReducedModel; repeatable",
    )


def _robot(args: argparse.Namespace):
    import nop

    lock = locks(args)
    return nop.Robot.from_urdf(args.urdf, locked_joints=lock) if getattr(args, "urdf", None) else nop.Robot.xarm6()


def _rollouts(args: argparse.Namespace) -> int:
    import nop

    if args.system == "unicycle":
        return _system_rollouts(args)
    robot = _robot(args)
    # A robot of your own: the torque clip at its URDF effort limits when every joint has one (Config.for_robot).
    config = (nop.Config.load(args.config) if args.config else nop.Config.paper_data()).for_robot(robot)
    sharded = not str(args.out).endswith(".npz")
    if args.resume and not sharded:
        from nop.errors import config_error

        raise config_error("resume", True, "--out FOLDER with --resume (a .npz is written at once; a sharded folder can be resumed)")
    ds = nop.rollouts(
        n=args.n,
        seed=args.seed,
        config=config,
        robot=robot,
        threads=args.threads,
        stride=args.stride,
        float32=args.float32,
        progress=not args.no_progress,
        backend="local" if args.ray is None else "ray",
        ray_address=args.ray or None,
        out=args.out if sharded else None,
        shard_rollouts=args.shard_rollouts,
        resume=args.resume,
    )
    m = ds.metadata
    # A resumed run's wall time is its own: the rate of the pairs it made.
    made = len(ds) - (m["resumed"][-1].get("kept_pairs", 0) if m.get("resumed") else 0)
    rate = f"{made / m['wall_seconds']:,.0f} pairs/s, {m.get('backend', 'local')}"
    if sharded:
        size = sum(s["bytes"] for s in ds.shards)
        wall = m["wall_seconds"]
        print(f"{ds!r}\nwrote {args.out}: {len(ds.shards)} shards and manifest.json ({size / 1e6:.1f} MB) in {wall:.2f} s ({rate})")
        for r in m.get("resumed", []):
            print(
                f"resumed: kept {r['kept_shards']} shards ({r.get('kept_pairs', '?')} pairs), {r['damaged_shards']} damaged ones made again"
            )
        return 0
    path = ds.save(args.out)
    print(f"{ds!r}\nwrote {path} ({path.stat().st_size / 1e6:.1f} MB) in {m['wall_seconds']:.2f} s ({rate}, {m['threads']} threads)")
    return 0


def _system_rollouts(args: argparse.Namespace) -> int:
    """`nop rollouts --system unicycle`: the unicycle's pairs (`nop.rollouts(system=nop.Unicycle())`), one .npz."""
    import nop
    from nop.errors import config_error

    for flag, value in (
        ("--urdf", args.urdf),
        ("--lock", args.lock or None),
        ("--resume", args.resume or None),
    ):
        if value is not None:
            raise config_error(
                flag.lstrip("-").replace("-", "_"),
                value,
                f"no {flag} with --system {args.system} (a system's pairs are made in memory, into one .npz)",
            )
    if not str(args.out).endswith(".npz"):
        raise config_error("out", args.out, f"a .npz file with --system {args.system} (sharded datasets are a robot's)")
    config = nop.Config.load(args.config) if args.config else nop.Config.paper_data()
    ds = nop.rollouts(
        n=args.n,
        seed=args.seed,
        config=config,
        system=nop.Unicycle(),
        threads=args.threads,
        stride=args.stride,
        float32=args.float32,
        progress=not args.no_progress,
        backend="local" if args.ray is None else "ray",
        ray_address=args.ray or None,
        shard_rollouts=args.shard_rollouts,
    )
    path = ds.save(args.out)
    rate = f"{len(ds) / ds.metadata['wall_seconds']:,.0f} pairs/s"
    print(f"{ds!r}\nwrote {path} ({path.stat().st_size / 1e6:.1f} MB, the {args.system}) in {ds.metadata['wall_seconds']:.2f} s ({rate})")
    return 0


def _reseal(args: argparse.Namespace) -> int:
    from nop.operators.export import reseal_card

    for path in args.path:
        card = reseal_card(path)
        print(f"sealed {card.path} (card_sha256 {card.to_dict()['card_sha256'][:16]}…)")
    return 0


# The studies' commands: flags to the study's options, its result printed (nop.studies).


def _demo(a: argparse.Namespace) -> int:
    import time

    from nop.studies.demo import DemoOptions, run

    start = time.perf_counter()
    plant = None if a.plant == "nop" else a.plant
    options = DemoOptions(
        Path(a.out), a.duration, a.seed, a.noise_std, a.urdf, a.models, plant, locks(a), bag=Path(a.bag) if a.bag else None
    )
    result = run(options)
    print()
    _print_table(result)
    skip = min(1.0, result.config["duration"] / 2)
    print(
        f"\n(tracking error over q and q̇ after the first {skip:g} s; prediction errors over the joint positions "
        f"(the paper's definition) after the first {skip:g} s unless stated; latency per predictor evaluation "
        f"inside the loop, one core; wrote {options.out}/figure.png, figure.pdf, results.json, table.md in "
        f"{time.perf_counter() - start:.1f} s)"
    )
    if "bag" in result.data:
        b = result.data["bag"]
        print(f"wrote {b['path']}: the {b['method']} run as a rosbag2 (MCAP; topics {', '.join(b['topics'].values())})")
    return 0


def _bench(a: argparse.Namespace) -> int:
    from nop.studies.bench import BenchOptions, run

    options = BenchOptions(
        out=Path(a.out) if a.out else None,
        quick=a.quick,
        scaling=not a.no_scaling,
        rollouts=not a.no_rollouts,
        pinocchio=not a.no_pinocchio,
        urdf=a.urdf,
        models=a.models,
        compensator_only=a.compensator,
        gym_only=a.gym,
        inference_only=a.inference,
        gym_envs=a.gym_envs,
        threads=a.threads,
        lock=locks(a),
    )
    result = run(options)
    if a.gym or a.compensator or a.inference:
        print(result.table)
    else:
        _print_table(result)
    if result.files:
        print(f"\nwrote {' and '.join(str(f) for f in result.files)}")
    return 0


def _pareto(a: argparse.Namespace) -> int:
    from nop.studies.pareto import ParetoOptions, run

    options = ParetoOptions(
        Path(a.out), a.delay, a.quick, a.model, a.pairs, a.duration, a.noise_std, a.data_noise_std, a.urdf, a.models, locks(a)
    )
    result = run(options)
    print()
    print(result.table)
    print(f"\n(wrote {result.files[1]}, .json, .png, .pdf in {result['wall_s']:.1f} s)")
    return 0


def _envelope(a: argparse.Namespace) -> int:
    from nop.studies.envelope import EnvelopeOptions, run

    result = run(EnvelopeOptions(Path(a.out), a.quick, a.seeds, a.duration, a.model, a.guard_threshold))
    print()
    print(result.table)
    print(f"\n(wrote {result.files[1]}, .json, .png, .pdf in {result['wall_s']:.1f} s)")
    return 0


def _mismatch(a: argparse.Namespace) -> int:
    from nop.studies.mismatch import MismatchOptions, run

    result = run(MismatchOptions(Path(a.out), a.quick, a.minutes, a.pairs, a.duration, dagger_iterations=a.dagger_iterations))
    print()
    print(result.table)
    print(f"\n(wrote {result.files[1]}, .json, .png, .pdf in {result['wall_s']:.0f} s)")
    return 0


def _delays(a: argparse.Namespace) -> int:
    from nop.studies.delays import DelaysOptions, answer, run

    result = run(DelaysOptions(Path(a.out), a.quick, a.seeds, a.duration, a.workers))
    print()
    print(answer(result.data))
    print()
    print(result.table)
    print(f"\n(wrote {result.files[1]}, .json, .png, .pdf in {result['wall_s']:.0f} s)")
    return 0


def _print_table(result) -> None:
    """A study's table and its notes (what it left out, and why)."""
    print(result.table)
    for note in result.notes:
        print(f"note: {note}")


def parser() -> argparse.ArgumentParser:
    """The `nop` command line: one subcommand per job, each calling its function."""
    import nop

    # Defaults are the core's: the paper's experiment, its data rollouts and its dataset options.
    paper, data, options = nop.Config(), nop.Config.paper_data(), nop.RolloutOptions()
    top = Parser(prog="nop", description="Delay-compensating predictor feedback with neural operators.")
    sub = top.add_subparsers(dest="command", required=True)
    _info_command(sub)
    _demo_command(sub, paper)
    _rollouts_command(sub, options)
    _bench_command(sub)
    _pareto_command(sub, paper, data)
    _envelope_command(sub, paper)
    _mismatch_command(sub)
    _delays_command(sub)
    _identify_command(sub)
    _card_command(sub)
    return top


def _info_command(sub: Any) -> None:
    """`nop info` and its flags."""
    info = sub.add_parser("info", help="print the dynamics of a robot (default: the bundled xArm6)")
    _robot_arguments(info, models=False)
    info.set_defaults(func=_info)


def _demo_command(sub: Any, paper: Any) -> None:
    """`nop demo` and its flags."""
    demo = sub.add_parser("demo", help="run the paper's experiment (default on the bundled xArm6) and write figure, results and table")
    _robot_arguments(demo)
    demo.add_argument("--out", default="out/demo", help="output folder, created with its parents as `mkdir -p` does (default out/demo)")
    demo.add_argument("--duration", type=positive_float, default=paper.duration, help=f"simulated seconds (default {paper.duration:g})")
    demo.add_argument("--seed", type=seed, default=0)
    demo.add_argument(
        "--noise-std",
        type=non_negative_float,
        default=paper.noise_std_q,
        help=f"measurement noise σ on q and q̇ (default {paper.noise_std_q:g}, the published figure's)",
    )
    demo.add_argument(
        "--plant",
        choices=["nop", "mujoco", "mujoco-balanced"],
        default="nop",
        help="the plant: nop's RK4 (default), or MuJoCo on the same URDF (pip install mujoco; the xArm6 needs mujoco-balanced)",
    )
    demo.add_argument(
        "--bag",
        default=None,
        metavar="PATH",
        help="also write the Case 2 run as a rosbag2 folder PATH (MCAP: joint states, commands, Ẑ, reference; nop.logs.write)",
    )
    demo.set_defaults(func=_demo)


def _rollouts_command(sub: Any, options: Any) -> None:
    """`nop rollouts` and its flags."""
    ro = sub.add_parser("rollouts", help="generate a training dataset (the paper's: 20 000 pairs)")
    _robot_arguments(ro, models=False)
    ro.add_argument("--n", type=positive_int, default=options.n_pairs, help=f"pairs (default {options.n_pairs})")
    ro.add_argument(
        "--out",
        required=True,
        help="output: a .npz file, or a folder for a sharded dataset (shards and manifest.json); "
        "missing parent folders are created, as `mkdir -p` does",
    )
    ro.add_argument("--seed", type=seed, default=0)
    ro.add_argument("--threads", type=threads, default=None, help="worker threads (default: all cores)")
    ro.add_argument("--config", default=None, help="a TOML/YAML nop.Config file (default: the paper's data config)")
    ro.add_argument("--stride", type=positive_int, default=options.stride, help=f"steps between pairs (default {options.stride})")
    ro.add_argument("--float32", action="store_true", help="store float32 arrays")
    ro.add_argument("--no-progress", action="store_true")
    ro.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run the rollouts as tasks on a Ray cluster (ray.init(address=ADDRESS); a local one without ADDRESS); needs nop[distributed]; "
        "an ADDRESS that does not answer within nop.dataset.distributed.RAY_CONNECT_TIMEOUT (30 s) is an error",
    )
    ro.add_argument(
        "--resume",
        action="store_true",
        help="finish the interrupted sharded run in --out FOLDER: keep the shards that verify, make the others (same arguments)",
    )
    ro.add_argument(
        "--shard-rollouts", type=positive_int, default=None, help="rollouts per shard and Ray task (default: about 2 000 pairs)"
    )
    ro.add_argument(
        "--system",
        choices=("robot", "unicycle"),
        default="robot",
        help="robot (default: the xArm6 or --urdf) or unicycle (nop.Unicycle() with its defaults; .npz output, no --urdf)",
    )
    ro.set_defaults(func=_rollouts)


def _bench_command(sub: Any) -> None:
    """`nop bench` and its flags."""
    bench = sub.add_parser("bench", help="latency of dynamics, predictors and the closed loop, with ratios")
    bench.add_argument(
        "--out",
        default="out/bench",
        help="folder for bench.json, bench.md and the scaling plot, created with its parents (default out/bench)",
    )
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--no-scaling", action="store_true", help="skip the predictor-cost-against-delay study")
    bench.add_argument("--no-rollouts", action="store_true", help="skip the rollouts benchmark (about 30 s)")
    bench.add_argument(
        "--no-pinocchio",
        action="store_true",
        help="do not time Pinocchio C++ beside the dynamics rows (its first build compiles for minutes; cached after)",
    )
    bench.add_argument(
        "--inference",
        action="store_true",
        help="only the two inference paths (ONNX Runtime, native) on the residual, a DeepONet, P̂ and M̂ at batch 1, interleaved",
    )
    bench.add_argument(
        "--compensator",
        action="store_true",
        help="only nop.Compensator's per-call cost from Python (measure + command, 20 ms-step predictor)",
    )
    bench.add_argument(
        "--gym",
        action="store_true",
        help="only env-steps/s of nop.adapters.gym's vectorised environment against MuJoCo's rollout, same arm, N and threads (gym.json)",
    )
    bench.add_argument("--gym-envs", type=positive_int, default=None, help="arms N of --gym (default 64, quick 16)")
    bench.add_argument("--threads", type=threads, default=None, help="threads of --gym, both engines (default min(2, cores))")
    _robot_arguments(bench)
    bench.set_defaults(func=_bench)


def _pareto_command(sub: Any, paper: Any, data: Any) -> None:
    """`nop pareto` and its flags."""
    pareto = sub.add_parser(
        "pareto",
        help="accuracy against latency of every predictor (classical at several steps and tolerances, neural), with the Pareto front",
    )
    pareto.add_argument("--out", default="out/pareto", help="output folder, created with its parents (default out/pareto)")
    pareto.add_argument(
        "--delay", type=positive_float, default=paper.delay, help=f"input delay D, s (default {paper.delay:g}, the paper's)"
    )
    pareto.add_argument("--quick", action="store_true", help="fewer variants, pairs and a shorter loop (for CI)")
    pareto.add_argument(
        "--model", action="append", default=[], metavar="ONNX", help="also measure this exported operator (its card beside it); repeatable"
    )
    pareto.add_argument("--pairs", type=positive_int, default=None, help="fresh evaluation pairs (default 2000, quick 200)")
    pareto.add_argument("--duration", type=positive_float, default=None, help="closed-loop seconds (default 20, quick 4)")
    pareto.add_argument(
        "--noise-std",
        type=non_negative_float,
        default=paper.noise_std_q,
        help=f"closed-loop measurement noise σ on q and q̇ (default {paper.noise_std_q:g}, the paper's figure)",
    )
    pareto.add_argument(
        "--data-noise-std",
        type=non_negative_float,
        default=data.noise_std_q,
        help=f"measurement noise σ of the evaluation rollouts (default {data.noise_std_q:g}, the paper's data)",
    )
    _robot_arguments(pareto)
    pareto.set_defaults(func=_pareto)


def _envelope_command(sub: Any, paper: Any) -> None:
    """`nop envelope` and its flags."""
    env = sub.add_parser(
        "envelope",
        help="every predictor (numerical, neural, guarded) over a grid of reference amplitude × frequency, with divergences counted",
    )
    env.add_argument("--out", default="out/envelope", help="output folder, created with its parents (default out/envelope)")
    env.add_argument("--quick", action="store_true", help="a 2 × 2 grid, one seed, 4 s loops (for CI)")
    env.add_argument("--seeds", type=positive_int, default=None, help="seeds per grid point (default 3, quick 1)")
    env.add_argument("--duration", type=positive_float, default=None, help="closed-loop seconds (default 20, quick 4)")
    env.add_argument(
        "--model", action="append", default=[], metavar="ONNX", help="also run this exported operator, plain and guarded; repeatable"
    )
    env.add_argument(
        "--guard-threshold",
        type=non_negative_float,
        default=None,
        help=f"the guard's threshold (default {paper.guard_threshold:g}, Config's)",
    )
    env.set_defaults(func=_envelope)


def _identify(a: argparse.Namespace) -> int:
    """`nop identify LOG`: the estimate, its standard errors and how well the log determined it."""
    import json

    from nop.config import atomic_write_text
    from nop.identify import identify_file
    from nop.simulation import describe_robot

    adapt: dict[str, Any] = {"payload": not a.no_payload, "damping": a.damping}
    if a.payload_link:
        adapt["payload_link"] = a.payload_link
    if a.link:
        adapt["links"] = a.link
    if a.scaled_link:
        adapt["scaled_links"] = a.scaled_link
    robot = _robot(a)
    delay_range = tuple(a.delay_range) if a.delay_range else None
    log = _bag_log(a, robot)
    fit = identify_file(
        log if log is not None else a.log,
        robot,
        adapt=adapt,
        momentum_window=a.momentum_window,
        delay_range=delay_range,
        per_input=a.per_input,
        delay=a.delay,
        other_robot=a.other_robot,
    )
    if "delay" in fit and not fit["delay"].get("given"):
        d = fit["delay"]
        delays = ", ".join(f"{x * 1e3:.2f} ± {se * 1e3:.2f} ms" for x, se in zip(d["delays"], d["standard_errors"]))
        print(f"input delay{'s per input' if a.per_input else ''} from {d['intervals']} intervals: {delays}")
    print(f"identified from {a.log}: {fit['updates']} momentum balances, {fit['skipped']} intervals skipped")
    print("| parameter | nominal | estimate | standard error |\n| --- | --- | --- | --- |")
    for name, nominal, value, se in zip(fit["names"], fit["nominal"], fit["estimate"], fit["standard_errors"]):
        print(f"| {name} | {nominal:.6g} | {value:.6g} | {se:.2g} |")
    print(f"\nvariance factor {fit['variance_factor']:.3f} (near 1: the assumed noise holds); condition number {fit['condition']:.3g}")
    if a.out:
        record = {k: _plain(v) for k, v in fit.items() if k != "robot"}
        record["identified_robot"] = describe_robot(fit["robot"])
        atomic_write_text(a.out, json.dumps({"log": str(a.log), "adapt": adapt, **record}, indent=2))
        print(f"wrote {a.out}")
    return 0


def _bag_log(a: argparse.Namespace, robot: Any) -> dict[str, Any] | None:
    """`nop identify BAG`: the bag read into a log (nop.logs.read), its report printed; None for a .npz."""
    from nop import logs
    from nop.errors import config_error

    bag_flags = {"--joint-states": a.joint_states, "--commands": a.commands, "--command-joints": a.command_joints, "--applied": a.applied}
    if not logs.is_bag(a.log):
        for flag, value in bag_flags.items():
            if value is not None:
                raise config_error(flag.lstrip("-").replace("-", "_"), value, f"no {flag} with a .npz log (a bag's topics and joints)")
        return None
    topics = {"joint_states": a.joint_states, "commands": a.commands}
    joints = [j for j in a.command_joints.split(",") if j] if a.command_joints is not None else None
    log = logs.read(
        a.log,
        robot=robot,
        **{k: v for k, v in topics.items() if v is not None},
        command_joints=joints,
        applied=a.applied,
        dt=a.dt,
        measurement_stamps=a.measurement_stamps,
        command_stamps=a.command_stamps,
    )
    r = log["metadata"]["bag"]
    m, c = r["measurements"], r["commands_held"]
    print(
        f"read {a.log}: {m['kept']} of {m['messages']} joint states on {r['joint_states']} "
        f"(stamps moved ≤ {m['max_stamp_offset_s'] * 1e3:.3g} ms to the tick grid; left out: {m['same_tick']} second ones on a tick, "
        f"{m['before_first_command']} before the first command, {m['after_last_command']} after the last), "
        f"{c['messages']} commands on {r['commands']} held over {r['ticks']} ticks of {r['dt'] * 1e3:g} ms ({r['dt_from']}; "
        f"{c['held_ticks']} ticks held, longest {c['longest_hold_s'] * 1e3:.3g} ms)"
        + (f"; joints skipped: {', '.join(r['skipped_joints'])}" if r["skipped_joints"] else "")
    )
    return log


def _plain(v: Any) -> Any:
    """`v` with its arrays as lists, nested dicts too (for JSON)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v.tolist() if hasattr(v, "tolist") else v


def _identify_command(sub: Any) -> None:
    """`nop identify` and its flags."""
    ident = sub.add_parser(
        "identify", help="identify a payload, links or dampings from a log (nop.identify.save_log's .npz: measurements and inputs applied)"
    )
    ident.add_argument(
        "log",
        metavar="LOG",
        help="the log: a .npz (sample_times, measurements, applied, dt; see nop.identify) or a bag (a rosbag2 folder, "
        ".mcap, .db3 or a ROS 1 .bag; nop.logs.read)",
    )
    ident.add_argument("--joint-states", default=None, metavar="TOPIC", help="a bag's sensor_msgs/JointState topic (default /joint_states)")
    ident.add_argument(
        "--commands",
        default=None,
        metavar="TOPIC",
        help="a bag's effort commands: std_msgs/Float64MultiArray or trajectory_msgs/JointTrajectory (default /effort_controller/commands)",
    )
    ident.add_argument(
        "--command-joints",
        default=None,
        metavar="NAMES",
        help="the joints of the Float64MultiArray commands' values, comma-separated (default the robot's order)",
    )
    ident.add_argument("--applied", default=None, metavar="TOPIC", help="a bag's inputs as the plant received them (nop's /nop/applied)")
    ident.add_argument(
        "--dt",
        type=positive_float,
        default=None,
        metavar="S",
        help="a bag's control step, s (default its nop metadata's, else the commands' median spacing)",
    )
    ident.add_argument(
        "--measurement-stamps", choices=("header", "receive"), default="header", help="a bag's joint-state times (default header)"
    )
    ident.add_argument("--command-stamps", choices=("header", "receive"), default="receive", help="a bag's command times (default receive)")
    _robot_arguments(ident, models=False)
    ident.add_argument("--no-payload", action="store_true", help="do not estimate a point-mass payload on --payload-link")
    ident.add_argument("--payload-link", default=None, metavar="LINK", help="the payload's link (default the last body)")
    ident.add_argument("--link", action="append", default=[], metavar="LINK", help="estimate this link's ten parameters; repeatable")
    ident.add_argument("--scaled-link", action="append", default=[], metavar="LINK", help="estimate a scale of this link ('*': all)")
    ident.add_argument("--damping", action="store_true", help="estimate each joint's viscous damping too")
    ident.add_argument(
        "--momentum-window",
        type=non_negative_float,
        default=None,
        metavar="S",
        help="shortest span of one balance, s (default the core's 0.2)",
    )
    ident.add_argument(
        "--delay-range",
        nargs=2,
        type=non_negative_float,
        default=None,
        metavar=("LO", "HI"),
        help="estimate the input delay within [LO, HI] s from the log's commanded inputs first (nop.identify.identify_delay)",
    )
    ident.add_argument("--per-input", action="store_true", help="with --delay-range, one delay per input")
    ident.add_argument(
        "--delay", type=non_negative_float, default=None, metavar="S", help="the input delay, s, when it is known (with commanded inputs)"
    )
    ident.add_argument("--out", default=None, metavar="JSON", help="also write the estimate and the identified robot's record here")
    ident.add_argument(
        "--other-robot",
        action="store_true",
        help="fit a log whose recorded robot (metadata.robot: name, joints) is not the model's; refused without it",
    )
    ident.set_defaults(func=_identify)


def _card_command(sub: Any) -> None:
    """`nop card reseal`."""
    card = sub.add_parser("card", help="model cards: reseal one edited on purpose")
    card_sub = card.add_subparsers(dest="card_command", required=True)
    reseal = card_sub.add_parser("reseal", help="set a card's card_sha256 to its contents' digest, after checking its fields")
    reseal.add_argument("path", nargs="+", metavar="PATH", help="the card (.json) or its model (.onnx)")
    reseal.set_defaults(func=_reseal)


def _mismatch_command(sub: Any) -> None:
    """`nop mismatch` and its flags."""
    mm = sub.add_parser(
        "mismatch",
        help="predictors on a plant that differs from their model (payload, damping, masses), with operators trained on plant data",
    )
    mm.add_argument("--out", default="out/mismatch", help="output folder, created with its parents (default out/mismatch)")
    mm.add_argument("--quick", action="store_true", help="one setting, tiny training (for CI)")
    mm.add_argument("--minutes", type=positive_float, default=None, help="training minutes per plant operator (default 3, quick 0.25)")
    mm.add_argument("--pairs", type=positive_int, default=None, help="training pairs per plant (default 20000, quick 2000)")
    mm.add_argument("--duration", type=positive_float, default=None, help="closed-loop seconds (default 20, quick 4)")
    mm.add_argument(
        "--dagger-iterations",
        type=non_negative_int,
        default=None,
        help="DAgger retrainings of each plant operator on its own loop, each with --minutes (default 2, quick 1; 0: none)",
    )
    mm.set_defaults(func=_mismatch)


def _delays_command(sub: Any) -> None:
    """`nop delays` and its flags."""
    dl = sub.add_parser(
        "delays",
        help="the delay estimated online (told 0.2 s, true 0.1-0.4 s, per input, drifting) against the loop that knows it, "
        "and the known-delay loop's margin",
    )
    dl.add_argument("--out", default="out/delays", help="output folder, created with its parents (default out/delays)")
    dl.add_argument("--quick", action="store_true", help="two true delays, one seed, 8 s loops, short sweeps (for CI)")
    dl.add_argument("--seeds", type=positive_int, default=None, help="seeds 0..N-1 of each case (default 3, quick 1)")
    dl.add_argument("--duration", type=positive_float, default=None, help="closed-loop seconds (default 20, quick 8)")
    dl.add_argument("--workers", type=threads, default=2, help="processes running the loops (default 2)")
    dl.set_defaults(func=_delays)


def main(argv: list[str] | None = None) -> int:
    import nop

    try:
        args = parser().parse_args(argv)
    except SystemExit as e:
        # A usage error (one line, nop.arguments.Parser) or --help: its status, returned as every other.
        return e.code if isinstance(e.code, int) else 2
    try:
        return args.func(args)
    except (nop.NopError, OSError) as e:
        print(f"nop: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # One line, as every other error; the commands stop promptly and leave nothing partial.
        print("nop: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

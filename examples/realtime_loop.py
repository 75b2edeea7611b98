"""Delay compensation in your own loop: a plant in another process, a 1 kHz controller here.

The plant process integrates the xArm6 in real time (RK4 through `nop.Robot.aba`). It
applies each command D = 0.2 s after the controller stamped it (the input delay; a
command that has not arrived by then leaves the last input held), and sends
measurements of its state, taken on the paper's schedule (gaps of 20–100 ms), with
noise, jitter on delivery (0–5 ms) and dropouts (10 %), over a local socket.

The controller runs `nop.Compensator` at 1 kHz on the wall clock: every tick it
reads whatever measurements have arrived (`measure(t_taken, x)`, late ones
included), computes `command(t)`, and sends it. A tick that starts after its
deadline is a deadline miss: counted, and the compensator holds the previous input
over it. At the end it prints the counts, the call latencies and the tracking error
the plant reports.

    python examples/realtime_loop.py --duration 5 --predictor numerical
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import socket
import struct
import time

import numpy as np

import nop

DT, DELAY, NV = 0.001, 0.2, 6
MEASUREMENT = struct.Struct(f"<d{2 * NV}d")  # t taken, x
COMMAND = struct.Struct(f"<d{NV}d")  # t commanded, u
END = struct.Struct("<dd")  # RMS tracking error after 1 s, ticks the plant overran


def plant(sock: socket.socket, t0: float, duration: float, seed: int) -> None:
    """The robot: real-time RK4, the input delay, noisy sparse jittery measurements."""
    robot, cfg = nop.Robot.xarm6(), nop.Config()
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(-0.01, 0.01, 2 * NV)])
    held = np.clip(robot.gravity(x[:NV]), -cfg.torque_limit, cfg.torque_limit)
    received: dict[int, np.ndarray] = {}
    outbox: list[tuple[float, bytes]] = []  # (delivery time, message)
    next_sample, errors, overruns = 0, [], 0
    phases = np.linspace(0.0, np.pi / 2, NV)
    steps = int(round(duration / DT))
    for k in range(steps):
        deadline = t0 + k * DT
        while time.monotonic() < deadline:
            pass
        if time.monotonic() > deadline + DT:
            overruns += 1
        while True:  # commands that arrived
            try:
                t, *u = COMMAND.unpack(sock.recv(COMMAND.size, socket.MSG_DONTWAIT))
            except BlockingIOError:
                break
            received[int(round(t / DT))] = np.array(u)
        # The command stamped D ago reaches the actuators now; else the last one is held.
        held = received.pop(k - int(round(DELAY / DT)), held)
        if k == next_sample:
            next_sample += int(rng.integers(20, 101))
            if rng.random() >= 0.1:  # 10 % lost
                meas = x + 0.005 * rng.standard_normal(2 * NV)
                outbox.append((time.monotonic() + rng.uniform(0.0, 0.005), MEASUREMENT.pack(k * DT, *meas)))
        now = time.monotonic()
        for item in [o for o in outbox if o[0] <= now]:
            sock.send(item[1])
            outbox.remove(item)
        t = k * DT
        if t >= 1.0:
            qd = cfg.reference_amplitude * np.sin(cfg.reference_frequency * t + phases)
            vd = cfg.reference_amplitude * cfg.reference_frequency * np.cos(cfg.reference_frequency * t + phases)
            errors.append(np.linalg.norm(x - np.concatenate([qd, vd])))
        x = robot.rk4_step(x, held, DT)
        if not np.all(np.isfinite(x)) or np.abs(x[NV:]).max() > 100.0:
            break
    rms = float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")
    sock.send(END.pack(rms if np.all(np.isfinite(x)) else float("inf"), overruns))


def controller(sock: socket.socket, t0: float, duration: float, predictor: str) -> dict:
    """The 1 kHz loop around nop.Compensator."""
    comp = nop.Compensator(predictor=predictor)
    steps = int(round(duration / DT))
    misses, latencies, k = 0, [], 0
    started, end = False, None
    while k < steps and end is None:
        deadline = t0 + k * DT
        while time.monotonic() < deadline:
            pass
        late_by = time.monotonic() - deadline
        if late_by > DT:
            # Missed: skip to the current tick; the compensator holds the last input meanwhile.
            skipped = int(late_by / DT)
            misses += skipped
            k += skipped
            if k >= steps:
                break
        while True:
            try:
                message = sock.recv(MEASUREMENT.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            if len(message) == END.size:  # the plant has finished (this loop fell behind it)
                end = message
                break
            t_taken, *x = MEASUREMENT.unpack(message)
            taken = int(round(t_taken / DT))
            if taken > k:  # the plant is ahead of this loop: the ticks between are missed
                misses += taken - k
                k = taken
            comp.measure(t_taken, np.array(x))
            started = True
        if started and end is None:
            start = time.perf_counter_ns()
            u = comp.command(k * DT)
            latencies.append(time.perf_counter_ns() - start)
            sock.send(COMMAND.pack(k * DT, *u))
        k += 1
    rms, overruns = END.unpack(end if end is not None else sock.recv(END.size))
    lat = np.array(latencies) * 1e-3
    return {
        "predictor": comp.predictor,
        "stats": comp.stats,
        "deadline_misses": misses,
        "plant_overruns": int(overruns),
        "command_median_us": float(np.median(lat)) if lat.size else float("nan"),
        "command_p99_us": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "rms_tracking_error": rms,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of real time (default 5)")
    parser.add_argument("--predictor", default="numerical", help="one of nop.PREDICTORS (default numerical)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    t0 = time.monotonic() + 1.0  # both processes start on the same tick of the shared clock
    proc = mp.get_context("fork").Process(target=plant, args=(theirs, t0, args.duration, args.seed), daemon=True)
    proc.start()
    result = controller(ours, t0, args.duration, args.predictor)
    proc.join(timeout=10)
    s = result["stats"]
    print(f"nop.Compensator ({result['predictor']}) at 1 kHz for {args.duration:g} s against a plant in another process")
    print(
        f"  measurements: {s['measurements']} used ({s['late_measurements']} late, replayed), "
        f"{s['stale_measurements']} stale, {s['expired_measurements']} too old"
    )
    misses, held = result["deadline_misses"], s["held_ticks"]
    print(f"  commands: {s['commands']}; deadline misses: {misses} (held ticks {held}); plant overruns: {result['plant_overruns']}")
    print(f"  command(): median {result['command_median_us']:.1f} µs, p99 {result['command_p99_us']:.1f} µs (Python wall time)")
    if s["predictor"]:
        print(f"  predictor: {s['predictor']}")
    print(f"  RMS tracking error after 1 s: {result['rms_tracking_error']:.4f} (nop.simulate's paper loop: about 0.22)")
    return result


if __name__ == "__main__":
    main()

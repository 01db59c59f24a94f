"""Serial acquisition throughput: TSF frames through a real pty into MCAP, with zero loss.

The emulator runs in its own process (its CPU is not counted); the acquisition process reads the
pty, parses, cuts the trial and writes every frame to MCAP. Rates are compared with the real rate
of 5 BioTacs (5 x 100 frames/s = 500 frames/s); the target is >= 20x (10,000 frames/s).
    python benchmarks/bench_serial.py [--frames 50000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from _harness import cpu_time, print_table, verdict

from tacticli.records import Movement, Stream, Trial
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq
from tacticli.rig import tsf
from tacticli.store import SessionWriter

REAL_RATE = 5 * 100.0  # frames/s of 5 BioTacs
TARGET = 20.0


def five_biotacs(frames: int, seed: int = 0) -> Trial:
    """One trial of 5 fingers at 100 Hz, ``frames`` frames in total."""
    rng = np.random.default_rng(seed)
    per = frames // 5
    t = np.arange(per, dtype=np.int64) * 10_000_000
    streams = {}
    for f in range(5):
        streams[f"biotac/F{f}"] = Stream(
            t + f * 1_000_000,
            {
                "electrodes": rng.integers(0, 4096, (per, 19)),
                "pdc": rng.integers(0, 4096, per),
                "tac": rng.integers(0, 4096, per),
                "tdc": rng.integers(0, 4096, per),
                "pac": rng.integers(0, 4096, (per, 22)),
            },
        )
    return Trial("bench", "biotac", "copper", Movement("static"), streams=streams)


def _emulate(conn, frames: int, raw_spi: bool, speed: float) -> None:
    wire = list(em.session_frames([five_biotacs(frames)], raw_spi=raw_spi))
    with em.PtyPort() as pty:
        conn.send(pty.path)
        pty.wait_for_reader(timeout=30, settle_s=0.05)
        em.Emulator(wire, pty.write, speed=speed).run()
        pty.wait_closed(10)
    conn.send(sum(1 for f in wire if f.type != tsf.EVENT))


def through_pty(frames: int, raw_spi: bool = False, speed: float = np.inf) -> dict:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_emulate, args=(child, frames, raw_spi, speed))
    proc.start()
    path = parent.recv()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.mcap"
        spec = [acq.TrialSpec("copper", Movement("static"))]
        box = {}

        def run() -> None:
            box["r"] = acq.acquire_serial(
                path, out, spec, sensor="biotac", session="bench", trigger=acq.Trigger("event")
            )

        wall, cpu = cpu_time(run)
        size = out.stat().st_size
    sent = parent.recv()
    proc.join(10)
    r = box["r"]
    # wall and CPU cover the whole call: opening the port, the emulator's 0.05 s settle, closing.
    return {
        "sent": sent,
        "written": r.frames_written,
        "lost": r.parser["lost"],
        "errors": r.parser["bad_crc"] + r.parser["malformed"],
        "wall_s": wall,
        "cpu_s": cpu,
        "mcap_bytes": size,
    }


def parse_only(frames: int, raw_spi: bool = False) -> tuple[float, float]:
    wire = b"".join(f.data for f in em.session_frames([five_biotacs(frames)], raw_spi=raw_spi))

    def run() -> None:
        p = tsf.FrameParser(keep_payload=False)
        n = 0
        for k in range(0, len(wire), 16384):
            n += len(p.feed(wire[k : k + 16384], 0))
        assert n == frames + 2

    return cpu_time(run)


def write_only(frames: int) -> tuple[float, float]:
    wire = [f for f in em.session_frames([five_biotacs(frames)]) if f.type == tsf.BIOTAC]
    rows = [tsf.biotac_fields(f.value) for f in wire]

    def run() -> None:
        with tempfile.TemporaryDirectory() as d, SessionWriter(Path(d) / "w.mcap") as w:
            w.begin_trial(five_biotacs(5))
            for f, fields in zip(wire, rows, strict=True):
                w.write_frame(f"biotac/F{f.sensor}", f.device_us * 1000, fields, f.device_us * 1000)
            w.end_trial()

    return cpu_time(run)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=50_000)
    ap.add_argument("--paced-s", type=float, default=3.0, help="seconds of the paced 20x run")
    args = ap.parse_args()
    n = args.frames - args.frames % 5

    rows = []
    for name, (wall, cpu) in (
        ("parse only (TSF 0x01)", parse_only(n)),
        ("parse only (raw SPI 0x02)", parse_only(n, raw_spi=True)),
        ("MCAP write only", write_only(n)),
    ):
        rows.append(
            {
                "stage": name,
                "frames": n,
                "frames/s": round(n / wall),
                "cpu_us/frame": round(cpu / n * 1e6, 2),
                "x real (500/s)": round(n / wall / REAL_RATE, 1),
            }
        )
    print_table("Stages in memory (one core)", rows)

    rows = []
    for name, raw, speed, frames in (
        ("pty unpaced, TSF 0x01", False, np.inf, n),
        ("pty unpaced, raw SPI 0x02", True, np.inf, n),
        (f"pty paced at {TARGET:g}x real", False, TARGET, int(args.paced_s * REAL_RATE * TARGET)),
    ):
        r = through_pty(frames, raw_spi=raw, speed=speed)
        rate = r["written"] / r["wall_s"]
        per_cpu = r["written"] / r["cpu_s"]
        rows.append(
            {
                "run": name,
                "data frames sent": r["sent"],
                "written": r["written"],
                "lost": r["lost"],
                "errors": r["errors"],
                "frames/s (wall)": round(rate),
                "cpu_us/frame": round(r["cpu_s"] / r["written"] * 1e6, 2),
                "frames per cpu-s": round(per_cpu),
                "x real (cpu)": round(per_cpu / REAL_RATE, 1),
                "x real (wall)": round(rate / REAL_RATE, 1),
                "zero loss": verdict(r["lost"] == 0 and r["written"] == r["sent"]),
                f">= {TARGET:g}x (cpu)": verdict(per_cpu / REAL_RATE >= TARGET),
            }
        )
        time.sleep(0.2)
    print_table("Through a pty into MCAP (emulator in another process)", rows)
    load = os.getloadavg()[0]
    print(
        f"\nload average {load:.1f} on {os.cpu_count()} cores while measuring."
        " `frames per cpu-s` is"
        " what one core sustains (CPU of the acquisition process, reader thread included);"
        " `frames/s (wall)` is what this shared machine delivered. The paced run offers"
        f" {TARGET * REAL_RATE:g} frames/s."
    )


if __name__ == "__main__":
    main()

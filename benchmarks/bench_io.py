"""Cost of reading a sensor log with every integrity check (`make bench`).

A ~30 MB sensor log (IMU at 100 Hz and fused UWB messages at 10 Hz of a 12-module robot) is read by
:func:`superball.io.mcap_log.read_mcap` (bounded open, footer and closing magic, summary CRC, every chunk
CRC and expanded size, data-section CRC) and, side by side in the same process, by the plain MCAP reader
with no CRC checked, collecting the same raw messages; the ratio is the checks' cost. The whole
``read_sensor_log`` (the checks plus JSON decoding) is timed too. Prints a table and writes benchmarks/results/bench_io.json; medians
of repeated runs, alternated.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from report import machine, report
from superball.io.mcap_log import read_mcap
from superball.io.sensor_log import IMU, UWB, SensorLogWriter, read_sensor_log


def write_log(path: Path, messages: int, seed: int = 0) -> None:
    """A synthetic sensor log of ``messages`` IMU messages (and one UWB message per 10)."""
    rng = np.random.default_rng(seed)
    setup = {"robot": "superball-v1", "modules": [f"n{k}" for k in range(12)], "n_anchors": 8,
             "anchors_nominal": rng.normal(size=(8, 3)).tolist(), "anchors_measured": {"0": [0.0, 0.0, 1.0]},
             "sensor_offset": 0.1, "ranging": {"mode": "broadcast", "rate": 15.0}, "imu_rate": 100.0}  # fmt: skip
    with SensorLogWriter(path, setup) as w:
        for k in range(messages):
            t = 0.01 * (k + 1)
            w.write(IMU, {"time": t, "acc": rng.normal(0, 3, (12, 3)).tolist(),
                          "gyro": rng.normal(0, 1, (12, 3)).tolist(), "mag": rng.normal(0, 30, (12, 3)).tolist()})  # fmt: skip
            if k % 10 == 9:
                ranges = [[t, int(a), int(b), float(d)] for a, b, d in
                          zip(rng.integers(0, 20, 40), rng.integers(0, 20, 40), rng.uniform(0.5, 8, 40))]  # fmt: skip
                w.write(UWB, {"time": t, "ranges": ranges})


def log_of_size(path: Path, megabytes: float) -> int:
    """Write a log of about ``megabytes`` MB (scaled from a small one); returns its message count."""
    write_log(path, 2000)
    imu = max(2000, int(2000 * megabytes * 1e6 / path.stat().st_size))
    write_log(path, imu)
    return imu + imu // 10


def plain_read(path: Path) -> list:
    """Metadata and raw messages in one pass of the MCAP stream reader with no CRC checked and nothing else
    checked: :func:`read_mcap`'s loop without its checks."""
    out, meta, channels = [], {}, {}
    with open(path, "rb") as fh:
        for r in StreamReader(fh, validate_crcs=False).records:
            if isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message):
                ch = channels[r.channel_id]
                out.append((ch.topic, ch.message_encoding, r.log_time, r.data))
            elif isinstance(r, Metadata):
                meta[r.name] = dict(r.metadata)
    assert meta
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--megabytes", type=float, default=30.0, help="size of the log [MB] (default: 30)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of each reader (default: 5)")
    ap.add_argument("--out", default="benchmarks/results/bench_io.json", help="JSON output")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.mcap"
        n = log_of_size(path, args.megabytes)
        size = path.stat().st_size
        checked, plain, full = [], [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            got = read_mcap(path, "sensor log").messages
            checked.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ref = plain_read(path)
            plain.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            log = read_sensor_log(path)
            full.append(time.perf_counter() - t0)
        assert got == ref and len(got) == n == sum(len(v) for v in log.messages.values()), (len(got), n)
    c, p, f = statistics.median(checked), statistics.median(plain), statistics.median(full)
    rows = [
        (f"read a {size / 1e6:.1f} MB sensor log ({n} messages) with every check (read_mcap)", f"{c:.2f} s", "-"),
        ("same bytes, the same one-pass loop with no check", f"{p:.2f} s", "-"),
        ("integrity checks' cost", f"{(c / p - 1) * 100:+.0f} % ({c - p:+.2f} s)", "small against the read"),
        ("the whole read_sensor_log (checks + JSON decoding of every message)", f"{f:.2f} s", "-"),
    ]
    report(rows, {"machine": machine(), "bytes": size, "messages": n, "checked_s": checked, "plain_s": plain,
                  "sensor_log_s": full, "checked_median_s": c, "plain_median_s": p, "ratio": c / p}, args.out,
           footer=f"medians of {args.repeats} alternated runs in one process")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

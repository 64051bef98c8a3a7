"""SQLite writers under contention: SQLite's busy handler alone vs this process's queue (app/storage/db.py).

    python bench/bench_sqlite_queue.py [--threads 40] [--transactions 10] [--hold-ms 5 30]

Each thread runs ``--transactions`` write transactions (BEGIN IMMEDIATE, an insert, ``--hold-ms``
of work, COMMIT; WAL, synchronous=FULL, as the service runs). "busy handler" uses plain sqlite3
connections with the same 30 s busy timeout (the old way); "queued" goes through ``make_engine``.
Printed: transactions per second and the wait for a turn, p50/p99/max.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from sqlalchemy import Engine, text

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from app.storage.db import SQLITE_BUSY_TIMEOUT_S, make_engine


def busy_handler_writer(path: Path, hold: float) -> Callable[[int], float]:
    connection = sqlite3.connect(path, timeout=SQLITE_BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False)
    connection.execute("PRAGMA synchronous=FULL")

    def write(value: int) -> float:
        started = time.monotonic()
        connection.execute("BEGIN IMMEDIATE")
        waited = time.monotonic() - started
        connection.execute("INSERT INTO t VALUES (?)", (value,))
        time.sleep(hold)
        connection.execute("COMMIT")
        return waited

    return write


def queued_writer(engine: Engine, hold: float) -> Callable[[int], float]:
    def write(value: int) -> float:
        with engine.connect() as connection:
            started = time.monotonic()
            with connection.begin():
                waited = time.monotonic() - started
                connection.execute(text("INSERT INTO t VALUES (:v)"), {"v": value})
                time.sleep(hold)
        return waited

    return write


def run(kind: str, threads: int, transactions: int, hold: float) -> tuple[float, np.ndarray]:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.db"
        engine = make_engine(f"sqlite:///{path}")
        with engine.begin() as connection:
            connection.execute(text("CREATE TABLE t (x INTEGER)"))
        waits: list[float] = []
        lock = threading.Lock()

        def worker() -> None:
            write = busy_handler_writer(path, hold) if kind == "busy handler" else queued_writer(engine, hold)
            for i in range(transactions):
                waited = write(i)
                with lock:
                    waits.append(waited)

        pool = [threading.Thread(target=worker) for _ in range(threads)]
        started = time.monotonic()
        for thread in pool:
            thread.start()
        for thread in pool:
            thread.join()
        elapsed = time.monotonic() - started
        engine.dispose()
    return len(waits) / elapsed, np.asarray(waits) * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=40)
    parser.add_argument("--transactions", type=int, default=10)
    parser.add_argument("--hold-ms", type=float, nargs="+", default=[5.0, 30.0])
    args = parser.parse_args()
    print(f"{args.threads} threads x {args.transactions} transactions")
    print(f"{'hold':>6} {'writers':>13} {'txn/s':>7} {'wait p50':>9} {'p99':>8} {'max':>8}")
    for hold in args.hold_ms:
        for kind in ("busy handler", "queued"):
            rate, waits = run(kind, args.threads, args.transactions, hold / 1000)
            p50, p99 = np.percentile(waits, [50, 99])
            print(f"{hold:>4.0f}ms {kind:>13} {rate:>7.0f} {p50:>7.0f}ms {p99:>6.0f}ms {waits.max():>6.0f}ms")


if __name__ == "__main__":
    main()

"""Load on a real ``patopt serve``: 50 concurrent submissions, then ~200 status polls a
second for 30 s; prints the error count, lost jobs and the status latency (p50, p99).

    PYTHONPATH=. python benchmarks/bench_service.py [--seconds 30] [--rate 200]
        [--database postgresql://...]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from service_helpers import DATA, Server, wait_for  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=200.0, help="status polls per second")
    ap.add_argument("--submissions", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--database", help="a PostgreSQL URL (default: embedded SQLite)")
    args = ap.parse_args()
    config = (DATA / "service_small.toml").read_text()
    base = np.loadtxt(DATA / "service_deviations.csv", delimiter=",", usecols=range(1, 13))[0]
    extra = ["--database", args.database] if args.database else []
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp) / "data", *extra, workers=args.workers, token="bench-token-123")
        srv.start()
        try:
            run(srv, args, config, base)
        finally:
            srv.stop()


def run(srv, args, config, base):
    def submit(i):
        d = ",".join(f"{v * (1 + i / 100):.6f}" for v in base)
        body = {"command": "evaluate", "config": config, "files": {"deviations.csv": f"p{i},{d}\n"}}
        with srv.client() as c:
            t = time.perf_counter()
            r = c.post("/api/v1/jobs", json=body)
            return r.status_code, r.json().get("id"), time.perf_counter() - t

    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(args.submissions) as pool:
        subs = list(pool.map(submit, range(args.submissions)))
    t_sub = time.perf_counter() - t0
    bad = [s for s in subs if s[0] != 201]
    ids = [s[1] for s in subs if s[0] == 201]
    sub_lat = np.sort([s[2] for s in subs])
    print(
        f"{args.submissions} concurrent submissions in {t_sub:.2f} s: {len(bad)} errors, "
        f"latency p50 {1e3 * np.median(sub_lat):.0f} ms, max {1e3 * sub_lat[-1]:.0f} ms"
    )

    n_threads = 16
    period = n_threads / args.rate
    lat, errors, lock = [], [], threading.Lock()
    stop = time.perf_counter() + args.seconds

    def poll(k):
        next_t = time.perf_counter() + k * period / n_threads
        n = 0
        with srv.client() as c:
            while True:
                now = time.perf_counter()
                if now >= stop:
                    return
                if now < next_t:
                    time.sleep(next_t - now)
                next_t += period
                t = time.perf_counter()
                try:
                    r = c.get(f"/api/v1/jobs/{ids[(k + n) % len(ids)]}/progress")
                    ok = r.status_code == 200
                except Exception as exc:  # noqa: BLE001
                    ok, r = False, exc
                dt = time.perf_counter() - t
                with lock:
                    lat.append(dt)
                    if not ok:
                        errors.append(getattr(r, "status_code", repr(r)))
                n += 1

    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(n_threads) as pool:
        list(pool.map(poll, range(n_threads)))
    elapsed = time.perf_counter() - t0
    lat = np.sort(lat)
    with srv.client() as c:
        finished = [wait_for(c, i, timeout=600) for i in ids]
        listed = {j["id"] for j in c.get("/api/v1/jobs", params={"limit": 10000}).json()["jobs"]}
    ok = sum(j["status"] == "succeeded" for j in finished)
    lost = len(set(ids) - listed)
    wrong = sum(
        j["result"]["patterns"][0]["name"] != f"p{i}"
        for i, j in enumerate(finished)
        if j["status"] == "succeeded"
    )
    print(
        f"{len(lat)} status polls in {elapsed:.1f} s ({len(lat) / elapsed:.0f}/s, target "
        f"{args.rate:.0f}/s): {len(errors)} errors; latency p50 {1e3 * lat[len(lat) // 2]:.1f} "
        f"ms, p95 {1e3 * lat[int(0.95 * (len(lat) - 1))]:.1f} ms, p99 "
        f"{1e3 * lat[int(0.99 * (len(lat) - 1))]:.1f} ms, max {1e3 * lat[-1]:.1f} ms"
    )
    print(
        f"jobs: {ok}/{len(ids)} succeeded, {lost} lost, {wrong} with another job's result; "
        f"{args.workers} workers, database {'PostgreSQL' if args.database else 'SQLite'}"
    )


if __name__ == "__main__":
    main()

"""A real ``patopt serve`` process for the tests and the benchmark."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
FINAL = ("succeeded", "failed", "cancelled", "interrupted")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``python -m patopt serve`` on a free localhost port, with its log in ``data``."""

    def __init__(self, data, *args, token=None, workers=2):
        self.data = Path(data)
        self.data.mkdir(parents=True, exist_ok=True)
        self.args, self.token, self.workers = list(args), token, workers
        self.proc = None
        self.log_path = self.data / "server.log"

    def start(self, timeout=90.0):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [
            sys.executable,
            "-m",
            "patopt",
            "serve",
            "--port",
            str(self.port),
            "--data",
            str(self.data),
            "--workers",
            str(self.workers),
            *self.args,
        ]
        if self.token is not None:
            token_file = self.data / "token.txt"
            token_file.write_text(self.token + "\n")
            cmd += ["--token-file", str(token_file)]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])]
        )
        self.log = open(self.log_path, "a")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env)
        t0 = time.time()
        with self.client() as c:
            while True:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"server exited:\n{self.log_path.read_text()}")
                try:
                    if c.get("/api/v1/health").status_code == 200:
                        return self
                except httpx.TransportError:
                    pass
                if time.time() - t0 > timeout:
                    raise RuntimeError(f"server did not start:\n{self.log_path.read_text()}")
                time.sleep(0.2)

    def client(self, token="default", **kw) -> httpx.Client:
        token = self.token if token == "default" else token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60.0, **kw)

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None:
            self.log.close()

    def kill9(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()
        self.log.close()


def wait_for(client, job_id, timeout=300.0, until=FINAL) -> dict:
    t0 = time.time()
    while True:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        if time.time() - t0 > timeout:
            raise TimeoutError(f"job {job_id} still {job['status']}: {job}")
        time.sleep(0.3)

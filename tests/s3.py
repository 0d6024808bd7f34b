"""A real S3 endpoint for the tests: ``moto_server`` on a free loopback port, as a process.

pyarrow reaches it with ``s3://BUCKET/PREFIX?endpoint_override=127.0.0.1:PORT&scheme=http``
and the (fake) credentials this module puts in the environment.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

CREDENTIALS = {"AWS_ACCESS_KEY_ID": "trl-test", "AWS_SECRET_ACCESS_KEY": "trl-test-secret",
               "AWS_DEFAULT_REGION": "us-east-1", "AWS_EC2_METADATA_DISABLED": "true"}


class S3Unavailable(RuntimeError):
    pass


class MotoServer:
    """``moto_server -H 127.0.0.1 -p PORT`` for the test session; stopped by its PID."""

    def __init__(self) -> None:
        # This interpreter's moto (a ``moto_server`` on PATH may be another Python's, of another version).
        exe = Path(sys.executable).with_name("moto_server")
        if not exe.exists():
            raise S3Unavailable("moto_server is not installed: pip install 'tactile-rl[test]' (moto[server])")
        self.port = self.free_port()
        self.endpoint = f"127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([str(exe), "-H", "127.0.0.1", "-p", str(self.port)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return
            except OSError:
                if self.proc.poll() is not None:
                    raise S3Unavailable(f"moto_server exited with {self.proc.returncode}") from None
                time.sleep(0.1)
        self.stop()
        raise S3Unavailable("moto_server did not listen within 30 s")

    @staticmethod
    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    def create_bucket(self) -> str:
        import pyarrow.fs as pafs

        name = f"trl-{uuid.uuid4().hex[:10]}"
        fs = pafs.S3FileSystem(endpoint_override=self.endpoint, scheme="http", region="us-east-1",
                               access_key=CREDENTIALS["AWS_ACCESS_KEY_ID"],
                               secret_key=CREDENTIALS["AWS_SECRET_ACCESS_KEY"], allow_bucket_creation=True)
        fs.create_dir(name)
        return name

    def uri(self, bucket: str, prefix: str = "study") -> str:
        return f"s3://{bucket}/{prefix}?endpoint_override={self.endpoint}&scheme=http"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def __enter__(self) -> MotoServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def set_credentials(env: dict[str, str] | os._Environ[str] = os.environ) -> None:
    env.update(CREDENTIALS)

"""A cluster of hosts on one machine, to rehearse a cluster before renting one.

Each host is a Linux network namespace with its own network stack and its own address in
``198.18.0.0/24`` (part of ``198.18.0.0/15``, the range RFC 2544 sets aside for benchmarks;
never routed), linked by a veth pair to a bridge that lives in a namespace of its own (the
switch). The machine's own network is not touched: no interface, route or rule is added
outside these namespaces, and nothing in a host can reach any address outside them.

- **head** (``198.18.0.2``): Ray's head node (``ray start --head``, 0 CPUs: it only drives)
  and the driver, ``trl``;
- **worker1**, **worker2**, … (``198.18.0.3`` …): ``ray start --address`` with 1 CPU each;
- **db** (``198.18.0.10``): a PostgreSQL server (``initdb`` / ``pg_ctl`` as the ``postgres``
  user), with a role ``trl`` whose password the server checks (``scram-sha-256``);
- **s3** (``198.18.0.11``): an S3 endpoint (``moto_server``), where moto is installed;
  otherwise run storage is a folder all hosts see (they share the machine's disk).

Every part reaches every other by its address, as on real machines; :meth:`Network.cut`
takes a host's link down (its packets go nowhere, its processes live on) and
:meth:`Network.mend` brings it back. Ray's token is set up as docs/cluster.md, step 4 says,
and the store's password as step 1 says: the driver has it in its store URL, each worker
node in its own ``~/.pgpass``. Needs root (namespaces need CAP_NET_ADMIN and CAP_SYS_ADMIN)
and iproute2; :func:`unavailable` says in one line why not.

Used by ``scripts/cluster_rehearsal.py`` and by ``tests/cluster`` (``tests/netns.py``).
"""

from __future__ import annotations

import contextlib
import os
import pwd
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

SUBNET = "198.18.0"
"""The hosts' /24, inside 198.18.0.0/15."""
HEAD_INDEX, FIRST_WORKER_INDEX, DB_INDEX, S3_INDEX = 2, 3, 10, 11
PG_PORT, S3_PORT, RAY_PORT = 5432, 5000, 6379
DB_NAME = DB_USER = "trl"
PG_SYSTEM_USER = "postgres"
"""PostgreSQL refuses to run as root: its server runs as this system user."""
START_TIMEOUT_S = 180.0
"""How long any one part may take to start on a loaded machine."""
ENV_DROPPED = ("RAY_ADDRESS", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "TRL_DB", "TRL_RUNS",
               "TRL_SCRATCH", "TRL_RAY_ADDRESS", "PGPASSWORD", "PGPASSFILE", "PGHOST", "PGPORT", "PGUSER",
               "PGDATABASE")
"""Variables of the calling environment no host inherits: each host gets its own."""
S3_CREDENTIALS = {"AWS_ACCESS_KEY_ID": "trl-rehearsal", "AWS_SECRET_ACCESS_KEY": "trl-rehearsal-secret",
                  "AWS_DEFAULT_REGION": "us-east-1", "AWS_EC2_METADATA_DISABLED": "true"}
"""moto's (fake) credentials, in every host's environment."""


class NamespacesUnavailable(RuntimeError):
    """This machine, or this process, cannot build namespaced hosts."""


def _run(cmd: Sequence[str], timeout: float = 60, **kw: object) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(list(cmd), check=True, capture_output=True, text=True, timeout=timeout, **kw)  # type: ignore[call-overload]
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"{' '.join(cmd)} failed ({exc.returncode}): {(exc.stderr or exc.stdout).strip()}") from None


def unavailable() -> str | None:
    """None where this process can build namespaced hosts; else why not, in one line."""
    if not sys.platform.startswith("linux"):
        return f"network namespaces are Linux's; this is {sys.platform}"
    if os.geteuid() != 0:
        return (f"network namespaces need root (CAP_NET_ADMIN, CAP_SYS_ADMIN); this process runs as uid "
                f"{os.geteuid()}")
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed (apt-get install -y iproute2)"
    probe = f"trl-probe-{os.getpid()}"
    try:
        _run(["ip", "netns", "add", probe])
        _run(["ip", "-n", probe, "link", "add", "br0", "type", "bridge"])
        _run(["ip", "-n", probe, "link", "add", "v0", "type", "veth", "peer", "name", "v1"])
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        return f"cannot build a network namespace with a bridge and a veth pair here ({exc})"
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True, check=False)
    return None


@dataclass(frozen=True)
class Host:
    name: str
    netns: str
    address: str
    port: str
    """Its link's end on the switch (``ip -n <switch> link set <port> down`` cuts it off)."""

    def command(self, *args: str) -> list[str]:
        """``args`` run on this host (in its namespace)."""
        return ["ip", "netns", "exec", self.netns, *args]


class Network:
    """The switch (a bridge in a namespace of its own) and the hosts linked to it."""

    def __init__(self, tag: str) -> None:
        self.tag = tag
        self.switch = f"trl-{tag}-sw"
        self.hosts: dict[str, Host] = {}
        _run(["ip", "netns", "add", self.switch])
        _run(["ip", "-n", self.switch, "link", "add", "br0", "type", "bridge"])
        _run(["ip", "-n", self.switch, "link", "set", "br0", "up"])

    def add(self, name: str, index: int) -> Host:
        netns, port, address = f"trl-{self.tag}-{name}", f"p{index}", f"{SUBNET}.{index}"
        _run(["ip", "netns", "add", netns])
        host = Host(name, netns, address, port)
        self.hosts[name] = host
        _run(["ip", "-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", netns])
        _run(["ip", "-n", self.switch, "link", "set", port, "master", "br0", "up"])
        _run(["ip", "-n", netns, "addr", "add", f"{address}/24", "dev", "eth0"])
        _run(["ip", "-n", netns, "link", "set", "eth0", "up"])
        _run(["ip", "-n", netns, "link", "set", "lo", "up"])
        return host

    def cut(self, host: Host) -> None:
        """Take ``host``'s link down: nothing reaches it or leaves it; its processes go on."""
        _run(["ip", "-n", self.switch, "link", "set", host.port, "down"])

    def mend(self, host: Host) -> None:
        _run(["ip", "-n", self.switch, "link", "set", host.port, "up"])

    def pids(self, host: Host) -> list[int]:
        """The processes running on ``host`` (in its namespace)."""
        out = subprocess.run(["ip", "netns", "pids", host.netns], capture_output=True, text=True, check=False)
        return [int(p) for p in out.stdout.split()]

    def close(self) -> None:
        """Stop whatever still runs on the hosts (only what was started there), then remove
        the namespaces (their links go with them)."""
        for host in self.hosts.values():
            for pid in self.pids(host):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        for netns in [h.netns for h in self.hosts.values()] + [self.switch]:
            subprocess.run(["ip", "netns", "del", netns], capture_output=True, check=False)
        self.hosts.clear()


def _group(pgid: int) -> list[int]:
    """The pids of process group ``pgid``, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[2]) == pgid:
                found.append(int(entry.name))
    return found


def stop_group(pgid: int) -> None:
    """SIGTERM to process group ``pgid``, SIGKILL to what is left after a second."""
    for sig, wait_s in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait_s
        while _group(pgid) and time.monotonic() < deadline:
            time.sleep(0.1)


def _pg_bindir() -> Path:
    candidates: list[Path] = []
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        candidates.append(Path(_run(["pg_config", "--bindir"], timeout=10).stdout.strip()))
    candidates.extend(sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True))
    for path in candidates:
        if (path / "initdb").exists() and (path / "pg_ctl").exists():
            return path
    raise NamespacesUnavailable("PostgreSQL server binaries not found (no initdb under `pg_config --bindir`); "
                                "install them with `apt-get install -y postgresql-15`")


@dataclass
class Cluster:
    """The hosts and what runs on them; :func:`start` builds it, :meth:`stop` takes it down."""

    root: Path
    network: Network
    password: str
    head: Host
    workers: list[Host]
    db: Host
    s3: Host | None
    bucket: str | None = None
    token: Path = Path()
    ray_groups: dict[str, int] = field(default_factory=dict)
    """Host name → process group of its ``ray start``."""
    moto: subprocess.Popen[bytes] | None = None
    pg_bindir: Path = Path()
    cpus_per_worker: int = 1

    # ------------------------------------------------------------------ addresses
    @property
    def ray_address(self) -> str:
        return f"{self.head.address}:{RAY_PORT}"

    def db_url(self, password: bool = True, database: str = DB_NAME) -> str:
        """The store as the driver names it: with the password (``password=False``: as the
        nodes' tasks get it, their ``~/.pgpass`` holding it)."""
        secret = f":{self.password}" if password else ""
        return f"postgresql+psycopg://{DB_USER}{secret}@{self.db.address}:{PG_PORT}/{database}"

    @property
    def socket_dir(self) -> Path:
        return self.root / "db"

    def local_db_url(self, database: str = DB_NAME) -> str:
        """The store through the server's Unix socket, from this machine's own namespace (a
        socket is a file, not in any host's network): what a test or the rehearsal reads
        the store by, whatever links are cut."""
        return f"postgresql+psycopg://{DB_USER}@/{database}?host={self.socket_dir}&port={PG_PORT}"

    def new_database(self, name: str) -> str:
        """A new, empty database ``name`` owned by ``trl`` (a fresh store); returns its name."""
        import psycopg

        with psycopg.connect(host=str(self.socket_dir), port=PG_PORT, user="postgres", dbname="postgres",
                             autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}" OWNER {DB_USER}'.encode())  # a name of the caller's code
        return name

    @property
    def runs_uri(self) -> str:
        """Run storage: the S3 host's bucket, or a folder every host sees."""
        if self.s3 is not None and self.bucket is not None:
            return f"s3://{self.bucket}/study?endpoint_override={self.s3.address}:{S3_PORT}&scheme=http"
        return (self.root / "shared").as_uri()

    def env(self, host: Host, home: str | None = None, **extra: str) -> dict[str, str]:
        """The environment of a process on ``host``: its own HOME and scratch folder, Ray's
        token as docs/cluster.md step 4 says, the S3 credentials."""
        env = {k: v for k, v in os.environ.items() if k not in ENV_DROPPED}
        env.update(S3_CREDENTIALS)
        env.update({"HOME": str(self.root / host.name / (home or "home")), "RAY_USAGE_STATS_ENABLED": "0",
                    "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(self.token),
                    "TRL_SCRATCH": str(self.root / host.name / "scratch" / "{node}"), "PYTHONUNBUFFERED": "1"})
        env.update(extra)
        return env

    def driver_env(self, **extra: str) -> dict[str, str]:
        """The driver's, on the head host: the store URL with its password, run storage."""
        return self.env(self.head, "driver-home", **{"TRL_DB": self.db_url(), "TRL_RUNS": self.runs_uri, **extra})

    def trl(self, *args: str, env: dict[str, str] | None = None, cwd: Path | None = None,
            **popen: object) -> subprocess.Popen[str]:
        """``trl ARGS`` on the head host, as a process of its own group."""
        cmd = self.head.command(sys.executable, "-m", "tactile_rl.cli", *args)
        return subprocess.Popen(cmd, env=env or self.driver_env(), cwd=cwd or self.root, text=True,  # type: ignore[call-overload]
                                start_new_session=True, **popen)

    def ray_address_arg(self) -> list[str]:
        return ["--executor", "ray", "--ray-address", self.ray_address]

    # ------------------------------------------------------------------ stopping
    def stop_ray(self, host: Host) -> None:
        pgid = self.ray_groups.pop(host.name, None)
        if pgid is not None:
            stop_group(pgid)

    def restart_ray(self, host: Host) -> None:
        """Stop ``host``'s Ray (its ``ray start``'s whole process group) and start it again:
        the head anew (on its port, with its token), a worker node joining the head."""
        self.stop_ray(host)
        shutil.rmtree(self.root / host.name / "ray", ignore_errors=True)
        if host == self.head:
            _ray_start(self, host, HEAD_ARGS)
        else:
            _ray_start(self, host, ["--address", self.ray_address, "--num-cpus", str(self.cpus_per_worker)])

    def stop(self) -> None:
        for name in list(self.ray_groups):
            self.stop_ray(self.network.hosts[name])
        if self.moto is not None and self.moto.poll() is None:
            self.moto.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.moto.wait(timeout=10)
        data = self.root / "db" / "data"
        if (data / "postmaster.pid").exists():
            subprocess.run(self.db.command("runuser", "-u", PG_SYSTEM_USER, "--", str(self.pg_bindir / "pg_ctl"),
                                           "-D", str(data), "-m", "immediate", "-w", "stop"),
                           capture_output=True, timeout=60, check=False)
        self.network.close()
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start(workers: int = 2, cpus_per_worker: int = 1, password: str = "rehearsal-pw", s3: bool = True,
          root: Path | None = None) -> Cluster:
    """Build the hosts and start every part; on any failure what was started is stopped."""
    why = unavailable()
    if why:
        raise NamespacesUnavailable(why)
    bindir = _pg_bindir()
    moto_exe = Path(sys.executable).with_name("moto_server")
    root = root or Path(tempfile.mkdtemp(prefix="trlc-"))  # short: Ray's sockets live under it
    root.chmod(0o711)  # the server's user reaches its folder below
    network = Network(f"{os.getpid() % 100000}")
    try:
        hosts = [network.add("head", HEAD_INDEX)]
        hosts += [network.add(f"worker{i + 1}", FIRST_WORKER_INDEX + i) for i in range(workers)]
        db = network.add("db", DB_INDEX)
        s3_host = network.add("s3", S3_INDEX) if s3 and moto_exe.exists() else None
        cluster = Cluster(root, network, password, hosts[0], hosts[1:], db, s3_host, pg_bindir=bindir)
        for host in hosts:
            (root / host.name / "home").mkdir(parents=True)
            (root / host.name / "driver-home").mkdir()
        (root / "shared").mkdir()
    except BaseException:
        network.close()
        shutil.rmtree(root, ignore_errors=True)
        raise
    try:
        _start_postgres(cluster)
        if cluster.s3 is not None:
            _start_moto(cluster, moto_exe)
        _start_ray(cluster, cpus_per_worker)
    except BaseException:
        cluster.stop()
        raise
    return cluster


def _start_postgres(c: Cluster) -> None:
    """initdb, a pg_hba that wants the password from every host (``scram-sha-256``) and
    trusts the local socket; the server on the db host's address; role and database ``trl``."""
    user = pwd.getpwnam(PG_SYSTEM_USER)
    folder = c.socket_dir
    folder.mkdir()
    os.chown(folder, user.pw_uid, user.pw_gid)
    data = folder / "data"
    as_pg = ["runuser", "-u", PG_SYSTEM_USER, "--"]
    _run(c.db.command(*as_pg, str(c.pg_bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth-local=trust",
                      "--auth-host=scram-sha-256", "-E", "UTF8", "--locale=C", "--no-sync"), timeout=START_TIMEOUT_S)
    (data / "pg_hba.conf").write_text(f"local all all trust\nhost all all {SUBNET}.0/24 scram-sha-256\n")
    options = (f"-p {PG_PORT} -c listen_addresses={c.db.address} -c unix_socket_directories={folder} "
               "-c max_connections=200 -c fsync=off -c synchronous_commit=off -c full_page_writes=off")
    _run(c.db.command(*as_pg, str(c.pg_bindir / "pg_ctl"), "-D", str(data), "-l", str(folder / "server.log"), "-w",
                      "-t", str(int(START_TIMEOUT_S)), "-o", options, "start"), timeout=START_TIMEOUT_S + 30)
    import psycopg

    with psycopg.connect(host=str(folder), port=PG_PORT, user="postgres", dbname="postgres", autocommit=True) as conn:
        conn.execute(f"CREATE ROLE {DB_USER} LOGIN PASSWORD '{c.password}'".encode())  # our own names
        conn.execute(f"CREATE DATABASE {DB_NAME} OWNER {DB_USER}".encode())


def _on_host_answers(host: Host, address: str, port: int, timeout: float = START_TIMEOUT_S) -> None:
    """Wait until ``address:port`` takes a TCP connection from ``host``."""
    probe = f"import socket; socket.create_connection(({address!r}, {port}), timeout=2).close()"
    deadline = time.monotonic() + timeout
    while subprocess.run(host.command(sys.executable, "-c", probe), capture_output=True, check=False).returncode:
        if time.monotonic() > deadline:
            raise RuntimeError(f"nothing answers at {address}:{port} from {host.name} after {timeout:.0f} s")
        time.sleep(0.3)


def _start_moto(c: Cluster, exe: Path) -> None:
    assert c.s3 is not None
    c.moto = subprocess.Popen(c.s3.command(str(exe), "-H", c.s3.address, "-p", str(S3_PORT)),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    _on_host_answers(c.s3, c.s3.address, S3_PORT)
    c.bucket = "trl-rehearsal"
    endpoint = f"{c.s3.address}:{S3_PORT}"
    make = (f"import pyarrow.fs as f; f.S3FileSystem(endpoint_override={endpoint!r}, scheme='http', "
            f"region='us-east-1', allow_bucket_creation=True).create_dir({c.bucket!r})")
    _run(c.head.command(sys.executable, "-c", make), env=c.env(c.head), timeout=START_TIMEOUT_S)


def _ray_start(c: Cluster, host: Host, args: list[str]) -> None:
    ray = str(Path(sys.executable).with_name("ray"))
    cmd = host.command(ray, "start", *args, "--node-ip-address", host.address, "--temp-dir",
                       str(c.root / host.name / "ray"), "--disable-usage-stats")
    proc = subprocess.Popen(cmd, env=c.env(host), start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    c.ray_groups[host.name] = proc.pid
    out, _ = proc.communicate(timeout=START_TIMEOUT_S)
    if proc.returncode != 0:
        raise RuntimeError(f"ray start on {host.name} failed:\n{out}")


HEAD_ARGS = ["--head", "--port", str(RAY_PORT), "--num-cpus", "0", "--include-dashboard", "false"]
"""The head node only drives (0 CPUs); no dashboard (``ray[default]``, not in the cluster extra)."""


def _start_ray(c: Cluster, cpus_per_worker: int) -> None:
    """The token (docs/cluster.md, step 4), the head (0 CPUs) and each worker node; each
    worker node's ``~/.pgpass`` holds the store's password (step 1)."""
    ray = str(Path(sys.executable).with_name("ray"))
    head_home = c.root / c.head.name / "home"
    plain = {k: v for k, v in c.env(c.head).items() if not k.startswith("RAY_AUTH")}
    _run(c.head.command(ray, "get-auth-token", "--generate"), env=plain, timeout=START_TIMEOUT_S)
    c.token = head_home / ".ray" / "auth_token"
    if not c.token.read_text().strip():
        raise RuntimeError("ray get-auth-token --generate wrote no token")
    _ray_start(c, c.head, HEAD_ARGS)
    c.cpus_per_worker = cpus_per_worker
    for worker in c.workers:
        pgpass = c.root / worker.name / "home" / ".pgpass"
        pgpass.write_text(f"{c.db.address}:{PG_PORT}:*:{DB_USER}:{c.password}\n")  # any database of trl's
        pgpass.chmod(0o600)
        _ray_start(c, worker, ["--address", c.ray_address, "--num-cpus", str(cpus_per_worker)])


@contextlib.contextmanager
def cluster(**kwargs: object) -> Iterator[Cluster]:
    """``with cluster(workers=2) as c:`` — :func:`start`, and :meth:`Cluster.stop` at the end."""
    c = start(**kwargs)  # type: ignore[arg-type]
    try:
        yield c
    finally:
        c.stop()

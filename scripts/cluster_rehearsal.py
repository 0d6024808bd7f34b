"""Rehearse a cluster on one machine before renting one (docs/cluster.md, *Try a cluster on
one machine*).

Builds hosts as Linux network namespaces, each with its own address in 198.18.0.0/24 on a
bridge of their own — head (Ray's head node and the driver), worker1 … (``ray start
--address``), db (PostgreSQL, password required), s3 (moto, if installed) — with the same
code the tests use (``tactile_rl/cluster/rehearsal.py``), then either runs a command on the
head host as the driver, or opens a shell there; everything is taken down at the end. Needs
root and iproute2; nothing outside the namespaces is touched or contacted.

    sudo .venv/bin/python scripts/cluster_rehearsal.py                      # a shell on the head host
    sudo .venv/bin/python scripts/cluster_rehearsal.py -- trl run contour --budget tiny --seeds 2 --executor ray
    sudo .venv/bin/python scripts/cluster_rehearsal.py --workers 3 --cpus 2 -- trl status

On the head host ``trl`` finds the store (``TRL_DB``, with its password), run storage
(``TRL_RUNS``), the cluster (``TRL_RAY_ADDRESS``) and Ray's token in its environment, as
docs/cluster.md's steps set them up on real machines; each worker host holds the store's
password in its own ``~/.pgpass``.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tactile_rl.cluster import rehearsal  # noqa: E402
from tactile_rl.store import display_url  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=2, help="worker hosts (default 2)")
    parser.add_argument("--cpus", type=int, default=1, help="CPUs each worker host offers Ray (default 1)")
    parser.add_argument("--no-s3", action="store_true", help="run storage in a shared folder, not on the S3 host")
    parser.add_argument("--password", default="rehearsal-pw", help="the store's password (role trl)")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="after --: what to run on the head host")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    why = rehearsal.unavailable()
    if why:
        print(f"error: cannot build namespaced hosts: {why}", file=sys.stderr)
        return 2
    started = time.monotonic()
    print(f"building {args.workers + 3} hosts (head, {args.workers} workers, db{'' if args.no_s3 else ', s3'}) …",
          flush=True)
    with rehearsal.cluster(workers=args.workers, cpus_per_worker=args.cpus, password=args.password,
                           s3=not args.no_s3) as cluster:
        print(f"up in {time.monotonic() - started:.0f} s:")
        for host in cluster.network.hosts.values():
            print(f"  {host.name:<8} {host.address:<13} ip netns exec {host.netns} …   "
                  f"(its link: ip -n {cluster.network.switch} link set {host.port} down|up)")
        env = cluster.driver_env(TRL_RAY_ADDRESS=cluster.ray_address)
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
        print(f"  TRL_DB={display_url(env['TRL_DB'])}  TRL_RUNS={env['TRL_RUNS']}  "
              f"TRL_RAY_ADDRESS={cluster.ray_address}", flush=True)
        if command:
            if command[0] == "trl":
                command = [sys.executable, "-m", "tactile_rl.cli", *command[1:]]
            print(f"on head: {shlex.join(command)}", flush=True)
            return subprocess.run(cluster.head.command(*command), env=env, cwd=os.getcwd(), check=False).returncode
        print("a shell on the head host; `exit` takes the cluster down", flush=True)
        shell = os.environ.get("SHELL", "/bin/bash")
        return subprocess.run(cluster.head.command(shell, "-i"), env={**env, "PS1": "head$ "}, cwd=os.getcwd(),
                              check=False).returncode


if __name__ == "__main__":
    sys.exit(main())

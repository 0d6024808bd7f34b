"""What a Ray cluster holds that can be read, searched for secrets: run as a driver of the
cluster, ``python ray_scan.py ADDRESS [MARKER…] < needles``, it prints one JSON object, part →
the needles (one per line on stdin) or markers found in it.

The parts are the cluster's state as Ray serves it to its state API and dashboard, read
here from the GCS through Ray's own state accessor (``ray._private.state``: ``ray.util.state``
itself needs the dashboard, which ``ray[default]`` brings and the cluster extra does not): the
job table (each driver's entrypoint, its config and runtime environment), the actor,
node, worker and placement-group tables, every task event (each task's name, function,
runtime environment, state changes and errors), and the internal key-value store of every
namespace Ray uses (the exported functions and actor classes, sessions, jobs, the
cluster's config). Needles come on stdin so that this driver's own command line (its job's
entrypoint) holds none of them; markers given as arguments are the opposite, a control: the
scan must find them in the job table.
"""

from __future__ import annotations

import json
import sys

NAMESPACES = [None, b"dashboard", b"session", b"tracing", b"ray_pdb", b"healthcheck", b"job", b"cluster", b"fun"]


def parts() -> dict[str, bytes]:
    import ray._private.state as state
    from ray.experimental import internal_kv

    accessor = state.state._connect_and_get_accessor()
    tables = {
        "jobs": accessor.get_job_table(skip_submission_job_info_field=False, skip_is_running_tasks_field=True),
        "actors": accessor.get_actor_table(None, None),
        "nodes": accessor.get_node_table(),
        "workers": accessor.get_worker_table(),
        "task events": accessor.get_task_events(),
        "placement groups": accessor.get_placement_group_table(),
    }
    out = {name: b"\0".join(x if isinstance(x, bytes) else repr(x).encode() for x in rows)
           for name, rows in tables.items()}
    for namespace in NAMESPACES:
        keys = internal_kv._internal_kv_list(b"", namespace=namespace)
        values = [k + b"=" + (internal_kv._internal_kv_get(k, namespace=namespace) or b"") for k in keys]
        out[f"kv {namespace.decode() if namespace else 'default'}"] = b"\0".join(values)
    return out


def main() -> None:
    import ray

    address, markers = sys.argv[1], sys.argv[2:]
    needles = [line for line in sys.stdin.read().splitlines() if line] + markers
    ray.init(address=address, log_to_driver=False, configure_logging=False)
    try:
        found = {name: [n for n in needles if n.encode() in data] for name, data in parts().items()}
        sizes = {name: len(data) for name, data in parts().items()}
    finally:
        ray.shutdown()
    print(json.dumps({"found": found, "bytes": sizes}))


if __name__ == "__main__":
    main()

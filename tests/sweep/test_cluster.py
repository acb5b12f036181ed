"""A sweep on a real Ray cluster on this machine that loses a node mid-trial.

Two Ray nodes are started as separate processes (``ray start --head`` and ``ray start
--address``, one CPU each, a 100 MB object store, their own ports, temporary folder and
authentication token), ``riskloco sweep --backend ray --address`` runs two tiny-env trials
across them (one per node), and the second node is killed (SIGKILL to every process of it, as
when a machine goes down) after its trial saved a checkpoint and before it ended. Then: the
sweep exits 0; the lost trial was retried by Ray on the surviving node and resumed from its
checkpoint; every trial ended once (one DONE marker, one status); each run's metrics.csv has
every iteration exactly once; and every trial's final weights, optimiser state and metrics
equal those of the same sweep run locally. Every Ray process the test started is stopped at
the end, on failure too (by process id: the nodes' process trees and any process that carries
the test's token path; never a machine-wide ``ray stop``, which would stop other users' Ray).

Deselected by default (marker ``cluster``): ``make test-cluster`` or ``pytest -m cluster
tests/sweep/test_cluster.py``. About 2 minutes on 2 cores.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.cluster

RAY = Path(sys.executable).with_name("ray")
#: 80 iterations of 8 worlds x 24 steps: checkpoints at iterations 50 and 80
STEPS = 8 * 24 * 80
TRIALS = ("ppo_a1_s0", "cvar-ppo_a0.25_s0")
SWEEP = [
    "sweep",
    "--env",
    "tiny",
    "--algos",
    "ppo,cvar-ppo",
    "--alphas",
    "0.25",
    "--seeds",
    "1",
    "--steps",
    str(STEPS),
    "--num-envs",
    "8",
    "--no-share-warmup",
    "--cpus-per-trial",
    "1",
    "--max-retries",
    "2",
]
#: columns of metrics.csv that measure time, not the run
TIMING = ("steps_per_s", "fps", "time", "seconds", "wall", "elapsed")


def _free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _parents() -> dict[int, int]:
    """pid -> parent pid of every process (from /proc)."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                out[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    return out


def descendants(pid: int) -> list[int]:
    """``pid`` and every process below it."""
    kids: dict[int, list[int]] = {}
    for p, pp in _parents().items():
        kids.setdefault(pp, []).append(p)
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += kids.get(p, [])
    return out


def _kill(pids: list[int], sig: int) -> None:
    for p in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(p, sig)


def _carrying(marker: str) -> list[int]:
    """The processes whose environment holds ``marker`` (the test's token path): every Ray
    process the test's nodes started, reparented or not."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if marker.encode() in (d / "environ").read_bytes():
                    out.append(int(d.name))
            except OSError:
                pass
    return out


class Cluster:
    """A head node and a worker node, each a ``ray start --block`` process."""

    def __init__(self, temp: Path):
        self.temp = temp
        token = temp / "token"
        token.write_text(secrets.token_hex(32))
        self.env = {
            **os.environ,
            "RAY_AUTH_TOKEN_PATH": str(token),
            "RAY_USAGE_STATS_ENABLED": "0",
            "PYTHONPATH": os.pathsep.join(
                [str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")]
            ),
        }
        self.marker = f"RAY_AUTH_TOKEN_PATH={token}"
        ports = _free_ports(16)
        self.address = f"127.0.0.1:{ports[0]}"
        self.head = self._start(
            "head",
            [
                "--head",
                "--port",
                ports[0],
                "--ray-client-server-port",
                ports[1],
                "--dashboard-port",
                ports[2],
                "--include-dashboard",
                "false",
                *self._node_ports(ports[3:9]),
            ],
        )
        self.worker = self._start(
            "worker", ["--address", self.address, *self._node_ports(ports[9:15])]
        )

    @staticmethod
    def _node_ports(p: list[int]) -> list:
        return [
            "--node-manager-port",
            p[0],
            "--object-manager-port",
            p[1],
            "--dashboard-agent-listen-port",
            p[2],
            "--dashboard-agent-grpc-port",
            p[3],
            "--metrics-export-port",
            p[4],
            "--runtime-env-agent-port",
            p[5],
        ]

    def _start(self, name: str, args: list) -> subprocess.Popen:
        cmd = [
            str(RAY),
            "start",
            "--block",
            "--num-cpus",
            "1",
            "--object-store-memory",
            str(100 * 1024 * 1024),
            "--temp-dir",
            str(self.temp),
            "--disable-usage-stats",
            *map(str, args),
        ]
        log = open(self.temp / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        return subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True
        )

    def wait_nodes(self, n: int, timeout: float = 180.0) -> None:
        """Until ``n`` nodes are alive (asked from a child process: this one stays no
        driver)."""
        probe = (
            f"import ray; ray.init(address={self.address!r}, log_to_driver=False); "
            "print(sum(x['Alive'] for x in ray.nodes()))"
        )
        t0 = time.time()
        while time.time() - t0 < timeout:
            for p, name in ((self.head, "head"), (self.worker, "worker")):
                assert p.poll() is None, f"ray {name} exited:\n{self.log(name)}"
            got = subprocess.run(
                [sys.executable, "-c", probe], env=self.env, capture_output=True, text=True
            )
            if got.returncode == 0 and got.stdout.strip().splitlines()[-1:] == [str(n)]:
                return
            time.sleep(1.0)
        raise AssertionError(
            f"{n} Ray nodes not alive after {timeout:.0f} s:\n{self.log('worker')}"
        )

    def log(self, name: str) -> str:
        return (self.temp / f"{name}.log").read_text()[-3000:]

    def kill_worker(self) -> list[int]:
        """SIGKILL every process of the worker node at once (a machine lost)."""
        pids = descendants(self.worker.pid)
        _kill(pids, signal.SIGKILL)
        self.worker.wait(timeout=30)
        return pids

    def stop(self) -> None:
        """Stop every process the nodes started: their trees (SIGTERM, then SIGKILL), then any
        process left that carries the test's token path."""
        trees = [q for p in (self.worker, self.head) for q in descendants(p.pid)]
        _kill(trees, signal.SIGTERM)
        deadline = time.time() + 10
        for p in (self.worker, self.head):
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, deadline - time.time()))
        _kill(trees + _carrying(self.marker), signal.SIGKILL)
        for p in (self.worker, self.head):
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)
        time.sleep(0.5)
        left = _carrying(self.marker)
        _kill(left, signal.SIGKILL)


@pytest.fixture
def cluster():
    pytest.importorskip("ray")
    # a short folder: Ray's socket paths under it must stay within 107 bytes
    temp = Path(tempfile.mkdtemp(prefix="rlray-", dir="/tmp"))
    c = None
    try:
        c = Cluster(temp)
        c.wait_nodes(2)
        yield c
    finally:
        if c is not None:
            c.stop()
            assert not _carrying(c.marker), "Ray processes left running"
        shutil.rmtree(temp, ignore_errors=True)


def _metrics(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def _untimed(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if not any(t in k for t in TIMING)} for r in rows]


def _victim(root: Path, node_pids: set[int]) -> Path | None:
    """The trial folder whose training runs on the worker node (its lock's pid) and has
    saved its first checkpoint but not finished."""
    for lock in root.glob("*/.lock"):
        try:
            pid = int(lock.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue
        run = lock.parent
        if pid in node_pids and (run / "checkpoints" / "ckpt_000050.pt").exists():
            if not (run / "DONE").exists():
                return run
    return None


def test_a_sweep_on_two_ray_nodes_survives_a_lost_node(cluster, tmp_path):
    t0 = time.time()
    root, local = tmp_path / "ray", tmp_path / "local"
    out = open(tmp_path / "sweep.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "riskloco.cli",
            *SWEEP,
            "--address",
            cluster.address,
            "--root",
            root,
        ],
        env=cluster.env,
        stdout=out,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        victim = None
        deadline = time.time() + 300
        while victim is None:
            assert proc.poll() is None, (tmp_path / "sweep.log").read_text()
            assert time.time() < deadline, "no trial ran on the worker node"
            victim = _victim(root, set(descendants(cluster.worker.pid)))
            time.sleep(0.1)
        rows_at_kill = len(_metrics(victim))
        killed = cluster.kill_worker()
        t_kill = time.time() - t0
        rc = proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            _kill(descendants(proc.pid), signal.SIGKILL)
    log = (tmp_path / "sweep.log").read_text()
    assert rc == 0, log
    assert 50 <= rows_at_kill < 80 and killed, (rows_at_kill, killed)
    status = json.loads((root / "sweep.json").read_text())
    assert sorted(status) == sorted(TRIALS), status
    for name in TRIALS:
        s = status[name]
        assert s["status"] == "finished" and s["env_steps"] >= STEPS, s
        marker = json.loads((root / name / "DONE").read_text())
        assert marker["env_steps"] == s["env_steps"]
        iters = [int(r["iteration"]) for r in _metrics(root / name)]
        assert iters == list(range(1, 81)), (name, iters)  # each iteration once, none lost
    assert status[victim.name]["resumed"] is True  # retried, from its checkpoint
    t_ray = time.time() - t0

    from riskloco.cli import main

    assert main([*SWEEP, "--backend", "local", "--root", str(local)]) == 0
    for name in TRIALS:
        a = torch.load(root / name / "checkpoints" / "last.pt", weights_only=False)
        b = torch.load(local / name / "checkpoints" / "last.pt", weights_only=False)
        assert a["iteration"] == b["iteration"] == 80
        for k in a["model"]:
            assert torch.equal(a["model"][k], b["model"][k]), (name, k)
        sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
        for i in sa:
            for k, v in sa[i].items():
                assert torch.equal(torch.as_tensor(v), torch.as_tensor(sb[i][k])), (name, i, k)
        assert _untimed(_metrics(root / name)) == _untimed(_metrics(local / name)), name
    print(
        f"\ncluster sweep: node killed at {t_kill:.0f} s (the victim {victim.name} at iteration "
        f"{rows_at_kill}), sweep done at {t_ray:.0f} s, local sweep and comparison done at "
        f"{time.time() - t0:.0f} s"
    )

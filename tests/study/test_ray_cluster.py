"""A study on a two-node Ray cluster (two ``ray start`` nodes on this machine) equals the local pool's."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from pneumarm.study import Study, run_study
from pneumarm.study import runner as study_runner

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def stop(node: subprocess.Popen[bytes], grace: float = 60.0) -> None:
    """End a ``ray start --block`` node and every process it started (its own session, nothing else)."""
    if node.poll() is None:
        os.killpg(node.pid, signal.SIGTERM)
        try:
            node.wait(grace)
        except subprocess.TimeoutExpired:
            pass
    try:  # its daemons, in the same process group, may outlive it
        os.killpg(node.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    node.wait(10)


def own_ports() -> list[str]:
    """Free ports for the services a node would otherwise open on fixed or shared defaults (the dashboard
    agent on 52365, the metrics export), so a node never collides with another Ray on this machine."""
    return ["--dashboard-agent-listen-port", str(free_port()), "--metrics-export-port", str(free_port())]


def start_node(command: str, arguments: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``ray start`` in a session of its own, its output kept in ``log`` for a failure's message."""
    with log.open("wb") as out:
        return subprocess.Popen([command, "start", *arguments], stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)


def tail(log: Path, lines: int = 15) -> str:
    return "\n".join(log.read_text(errors="replace").splitlines()[-lines:]) if log.exists() else "(no output)"


def start_head(command: str, common: list[str], temp: Path, attempts: int = 2) -> tuple[subprocess.Popen[bytes], int]:
    """The head node and its GCS port. A head that exits before its GCS listens is started again on fresh ports
    (once): a port probed free may be taken before Ray binds it. The failure names the head's last output."""
    failures = []
    for attempt in range(attempts):
        port = free_port()
        log = temp.parent / f"{temp.name}-head-{attempt}.log"
        head = start_node(command, ["--head", "--port", str(port), "--include-dashboard", "false",
                                    "--temp-dir", str(temp), *own_ports(), *common], log)
        deadline = time.monotonic() + 120
        while True:  # the head answers once its GCS listens
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                return head, port
            except OSError:
                if head.poll() is not None or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
        failures.append(f"attempt {attempt + 1} (port {port}, exit {head.poll()}):\n{tail(log)}")
        stop(head)
    pytest.fail("the Ray head node did not start:\n" + "\n".join(failures))


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, Path]]:
    """A head node and a second node of one CPU each on this machine, each with its own temp dir."""
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'pneumarm[ray]')")
    command = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    if command is None:
        pytest.skip("the ray command is not installed next to this Python")
    # Short temp dirs: Ray's socket paths inside them must stay within the 107 characters of a Unix socket.
    temps = [Path(tempfile.mkdtemp(prefix="pray")) for _ in range(2)]
    common = ["--block", "--num-cpus", "1", "--node-ip-address", "127.0.0.1", "--disable-usage-stats",
              "--object-store-memory", str(100 * 2**20)]
    nodes: list[subprocess.Popen[bytes]] = []
    try:
        head, port = start_head(command, common, temps[0])
        nodes.append(head)
        address = f"127.0.0.1:{port}"
        second_log = temps[1].parent / f"{temps[1].name}-node.log"
        nodes.append(start_node(command, ["--address", address, "--temp-dir", str(temps[1]), *own_ports(), *common],
                                second_log))
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
        try:
            deadline = time.monotonic() + 120
            while sum(1 for n in ray.nodes() if n["Alive"]) < 2:
                if nodes[1].poll() is not None or time.monotonic() > deadline:
                    pytest.fail(f"the second Ray node did not join:\n{tail(second_log)}")
                time.sleep(0.5)
            yield address, temps[1]
        finally:
            ray.shutdown()
    finally:
        for node in reversed(nodes):
            stop(node)
        for temp in temps:
            shutil.rmtree(temp, ignore_errors=True)
            for log in temp.parent.glob(f"{temp.name}-*.log"):
                log.unlink(missing_ok=True)


def test_a_study_on_a_two_node_cluster_equals_the_local_pool(
        cluster: tuple[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    address, _ = cluster
    study = Study(targets=["step:end:0.01"], grid={"extend.supply_pressure": [3.5e5, 4.5e5],
                                                   "controller.extend.natural_frequency": [10, 20, 30]})
    backends = []
    make_backend = study_runner.make_backend
    monkeypatch.setattr(study_runner, "make_backend", lambda *a: backends.append(make_backend(*a)) or backends[-1])
    remote = run_study(study, tmp_path / "ray", backend="ray", address=address, plots=False).table
    local = run_study(study, tmp_path / "local", workers=2, plots=False).table
    pd.testing.assert_frame_equal(local.drop(columns=["wall_time_s"]), remote.drop(columns=["wall_time_s"]))
    assert len(remote) == 6 and set(remote["status"]) == {"ok"}
    nodes = backends[0].nodes
    assert sum(nodes.values()) == 6
    assert len(nodes) == 2, f"the cases ran on {len(nodes)} node(s): {nodes}"  # both nodes took cases

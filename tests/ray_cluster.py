"""A real multi-node Ray cluster on this machine, for tests; stopped by the pids it started.

``LocalRayCluster(num_nodes=2).start()`` runs ``ray start --head ... --block`` and then
``ray start --address=127.0.0.1:P ... --block`` for each further node, each in its own process
group (``start_new_session=True``), each with its own explicit, free ports and its own short temp
dir (Unix socket paths are limited to ~107 characters), all with one generated
``RAY_AUTH_TOKEN`` (token auth stays on). ``stop()`` SIGTERMs each node's process group, then
SIGKILLs whatever is left, and returns the pids it started that are still alive (none, unless
something is badly wrong). ``ray stop`` is never used: it would stop every Ray process on the
machine, other people's too.

Everything listens on 127.0.0.1 (Ray reports the machine's interface address as the node
address anyway; the traffic stays on this machine).

``hidden={path: replacement}`` starts every node but the head as another machine would see this
one's files: in its own user, mount and PID namespaces (``unshare``, no root needed where the
kernel allows unprivileged user namespaces; ``isolation_unavailable()`` says why not), with each
``path`` covered by a bind mount of its ``replacement`` (say, the driver's checkout by a copy of
the code alone: what a node's image holds). Such a node has the custom resource
``ISOLATED_RESOURCE``, so a driver can tell it apart, and ``kill_node`` takes it down at once, as
a machine that is lost: SIGKILL to its namespace's first process, which the kernel follows by
killing every process in the namespace.
"""

from __future__ import annotations

import json
import os
import random
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil

RAY = Path(sys.executable).parent / "ray"
ISOLATED_RESOURCE = "isolated_node"
"""The custom resource (1) of a node started with hidden paths."""
UNSHARE = ["unshare", "--user", "--map-root-user", "--mount", "--pid", "--fork",
           "--kill-child=SIGKILL", "--mount-proc"]
"""A process in its own user (mapped to root, to mount), mount and PID namespaces; killed with
unshare, and all of the namespace with it."""
BIND_AND_EXEC = 'while [ "$1" != -- ]; do mount --bind "$2" "$1" || exit 97; shift 2; done; ' \
    'shift; exec "$@"'
"""sh -c: ``path replacement ... -- command``: bind each replacement over its path, then run."""


def isolation_unavailable() -> str | None:
    """Why this machine cannot start a node with hidden paths (``None`` if it can): unshare is
    missing, or the kernel refuses unprivileged user/mount/PID namespaces or the bind mount."""
    if shutil.which("unshare") is None:
        return "no unshare command (util-linux) on this machine"
    with tempfile.TemporaryDirectory() as scratch:
        hidden, cover = Path(scratch, "hidden"), Path(scratch, "cover")
        hidden.mkdir()
        cover.mkdir()
        (cover / "seen").touch()
        try:
            proc = subprocess.run([*UNSHARE, "sh", "-c", BIND_AND_EXEC, "sh", str(hidden),
                                   str(cover), "--", "test", "-e", str(hidden / "seen")],
                                  capture_output=True, text=True, timeout=20, check=False)
        except (OSError, subprocess.TimeoutExpired) as err:
            return f"unshare failed to run: {err}"
    if proc.returncode != 0:
        return ("this machine does not let an unprivileged user start a process in its own user, "
                f"mount and PID namespaces with a bind mount (unshare exit {proc.returncode}: "
                f"{proc.stderr.strip()[-300:]})")
    return None
WORKER_PORTS = 20
"""Ports in each node's worker port range (each worker process binds one)."""


def _can_bind(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(taken: set[int]) -> int:
    """A port the kernel says is free now (bind to 0), not in ``taken``; added to ``taken``."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in taken:
            taken.add(port)
            return port


def free_range(n: int, taken: set[int]) -> tuple[int, int]:
    """``n`` consecutive ports, all bindable now and none in ``taken``: (first, last)."""
    for _ in range(200):
        first = random.randrange(20000, 30000 - n)
        ports = range(first, first + n)
        if not taken.intersection(ports) and all(_can_bind(p) for p in ports):
            taken.update(ports)
            return first, first + n - 1
    raise RuntimeError(f"no {n} consecutive free ports found in 20000-30000")


@dataclass
class Node:
    name: str
    proc: subprocess.Popen
    temp_dir: Path
    log: Path
    ports: dict[str, int]
    isolated: bool = False
    seen: dict[int, psutil.Process] = field(default_factory=dict)
    """Every process of this node seen so far (pid -> handle, so pid reuse is detected)."""

    def track(self) -> None:
        """Remember the node's current processes: its process group, the Popen's descendants,
        and any process whose command line names the node's own temp dir."""
        pgid = self.proc.pid
        # the group id is only ours while its leader is unreaped (only we reap it, in poll())
        # or while a member we already know lives on
        group_is_ours = self.group_is_ours()
        marker = str(self.temp_dir)
        candidates: list[psutil.Process] = []
        try:
            root = psutil.Process(self.proc.pid)
            candidates = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            pass
        for p in psutil.process_iter():
            try:
                if (group_is_ours and os.getpgid(p.pid) == pgid) or any(
                        marker in a for a in p.cmdline()):
                    candidates.append(p)
            except (ProcessLookupError, psutil.Error, OSError):
                continue
        for p in candidates:
            try:
                p.create_time()  # fixes the identity used by is_running()
            except psutil.Error:
                continue
            self.seen.setdefault(p.pid, p)

    def failure(self) -> str | None:
        """Why this node is down, if it is: its ``ray start`` exited, or a gcs_server/raylet it
        started died (``ray start`` itself would only notice at a long startup timeout)."""
        if self.proc.poll() is not None:
            return f"ray start exited ({self.proc.returncode})"
        for name in ("gcs_server", "raylet"):
            procs = [p for p in self.seen.values() if _name(p) == name]
            if procs and not any(p in self.alive() for p in procs):
                return f"its {name} died"
        return None

    def group_is_ours(self) -> bool:
        """Whether the process group ``proc.pid`` is still this node's: its leader is not reaped
        yet (only we reap it, in ``poll()``), or a process we tracked is alive in it. (A group
        id of a dead group could be reused by somebody else's session.)"""
        if self.proc.poll() is None:
            return True
        for p in self.alive():
            try:
                if os.getpgid(p.pid) == self.proc.pid:
                    return True
            except OSError:
                continue
        return False

    def alive(self) -> list[psutil.Process]:
        out = []
        for p in self.seen.values():
            try:
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    out.append(p)
            except psutil.Error:
                continue
        return out


class LocalRayCluster:
    """``num_nodes`` Ray nodes of ``cpus_per_node`` CPUs each, on 127.0.0.1."""

    def __init__(self, num_nodes: int = 2, cpus_per_node: int = 1,
                 hidden: dict[Path, Path] | None = None, head_env: dict[str, str] | None = None):
        self.num_nodes = num_nodes
        self.cpus_per_node = cpus_per_node
        self.hidden = dict(hidden or {})
        """Paths every node but the head sees covered by another folder (the module's doc)."""
        self.head_env = dict(head_env or {})
        """Extra environment of the head's processes (say, Ray's health-check settings)."""
        self.token = secrets.token_hex(32)
        self.root = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))
        self.nodes: list[Node] = []
        self.retired: list[Node] = []
        """Nodes whose ``ray start`` failed and that were started again, or that were killed."""
        self.taken: set[int] = set()
        self.gcs_port: int | None = None

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.gcs_port}"

    def env(self, join: bool = True) -> dict[str, str]:
        """An environment for a node or driver of this cluster (``join``: ``RAY_ADDRESS`` set).

        ``RAY_AUTH_MODE=token`` as well as the token: only ``ray start --head`` and a driver that
        finds a local cluster by itself turn token auth on when they have a token; a joining
        ``ray start --address`` or a driver given an explicit address (``RAY_ADDRESS``) does not,
        sends no token, and is refused ("RAY_AUTH_MODE is currently 'disabled'")."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("RAY_ADDRESS", "RAY_AUTH_TOKEN_PATH")}
        env.update(RAY_AUTH_TOKEN=self.token, RAY_AUTH_MODE="token", RAY_USAGE_STATS_ENABLED="0")
        if join:
            env["RAY_ADDRESS"] = self.address
        return env

    # -- start ----------------------------------------------------------------------------------

    def _ports(self) -> dict[str, int]:
        lo, hi = free_range(WORKER_PORTS, self.taken)
        ports = {name: free_port(self.taken) for name in (
            "node-manager-port", "object-manager-port", "dashboard-agent-listen-port",
            "dashboard-agent-grpc-port", "metrics-export-port", "runtime-env-agent-port")}
        return {**ports, "min-worker-port": lo, "max-worker-port": hi}

    def _start_node(self, head: bool) -> Node:
        name = "head" if head else f"worker{len(self.nodes)}"
        # h0a, w1a, ...; a retried node gets the next letter (no name is a prefix of another)
        temp_dir = self.root / f"{name[0]}{len(self.nodes)}{chr(ord('a') + len(self.retired))}"
        temp_dir.mkdir()
        ports = self._ports()
        cmd = [str(RAY), "start", "--block", "--node-ip-address=127.0.0.1",
               f"--num-cpus={self.cpus_per_node}", f"--temp-dir={temp_dir}",
               "--disable-usage-stats"]
        env = self.env(join=False)
        isolated = not head and bool(self.hidden)
        if head:
            self.gcs_port = free_port(self.taken)
            cmd += ["--head", f"--port={self.gcs_port}", "--include-dashboard=false"]
            env.update(self.head_env)
        else:
            cmd += [f"--address={self.address}"]
        if isolated:
            cmd += [f"--resources={json.dumps({ISOLATED_RESOURCE: 1})}"]
        cmd += [f"--{k}={v}" for k, v in ports.items()]
        if isolated:
            covers = [str(p) for path, cover in self.hidden.items() for p in (path, cover)]
            cmd = [*UNSHARE, "sh", "-c", BIND_AND_EXEC, "sh", *covers, "--", *cmd]
        log = temp_dir.with_suffix(".log")
        with open(log, "wb") as out:
            proc = subprocess.Popen(cmd, env=env, stdout=out,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)
        node = Node(name, proc, temp_dir, log, ports, isolated)
        self.nodes.append(node)
        return node

    def start(self, timeout: float = 30.0, attempts: int = 3) -> LocalRayCluster:
        """Start the nodes; return once a driver sees ``num_nodes`` alive nodes.

        A node that fails to come up (its ``ray start``, gcs_server or raylet exits, or it is not
        seen alive within ``timeout`` seconds; say, a port was taken between the check and
        Ray's bind) is stopped and started again with fresh ports, up to ``attempts`` times."""
        def head() -> None:
            self._wait_for_head(self._start_node(head=True), timeout)
            self.wait_for_nodes(1, timeout)

        def joined() -> None:
            self._start_node(head=False)
            self.wait_for_nodes(len(self.nodes), timeout)

        self._with_retries(head, attempts)
        for _ in range(1, self.num_nodes):
            self._with_retries(joined, attempts)
        return self

    def _with_retries(self, step, attempts: int) -> None:
        for attempt in range(attempts):
            try:
                step()
                return
            except (NodeExited, TimeoutError):
                if attempt == attempts - 1:
                    raise
                failed = self.nodes.pop()
                self.retired.append(failed)
                _stop_nodes([failed], grace=2.0)

    def _wait_for_head(self, head: Node, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            head.track()
            if (why := head.failure()) is not None:
                raise NodeExited(f"the head failed: {why}:\n{self.logs()}")
            if _can_connect(self.gcs_port):
                return
            time.sleep(0.2)
        raise TimeoutError(f"the head's GCS port {self.gcs_port} did not open in {timeout} s:\n"
                           f"{self.logs()}")

    def alive_nodes(self) -> list[dict]:
        """The cluster's alive nodes as a fresh driver sees them: [{node_id, ip, cpus,
        isolated}]."""
        code = ("import json, ray; ray.init(logging_level='ERROR'); "
                "print('NODES', json.dumps([{'node_id': n['NodeID'], 'ip': n['NodeManagerAddress'],"
                " 'cpus': n['Resources'].get('CPU', 0), "
                f"'isolated': '{ISOLATED_RESOURCE}' in n['Resources']}}"
                " for n in ray.nodes() if n['Alive']]))")
        proc = subprocess.run([sys.executable, "-c", code], env=self.env(), capture_output=True,
                              text=True, timeout=20, check=False)
        for line in proc.stdout.splitlines():
            if line.startswith("NODES "):
                return json.loads(line[len("NODES "):])
        raise RuntimeError(f"driver failed (exit {proc.returncode}): {proc.stderr[-2000:]}")

    def wait_for_nodes(self, n: int, timeout: float) -> list[dict]:
        deadline = time.monotonic() + timeout
        nodes: list[dict] = []
        error = None
        while time.monotonic() < deadline:
            for node in self.nodes:
                node.track()
                if (why := node.failure()) is not None:
                    raise NodeExited(f"node {node.name} failed: {why}:\n{self.logs()}")
            try:
                nodes = self.alive_nodes()
                error = None
            except (RuntimeError, subprocess.TimeoutExpired) as err:
                error = err
            if len(nodes) >= n:
                return nodes
            time.sleep(0.5)
        raise TimeoutError(f"the driver saw {len(nodes)} alive Ray nodes, not {n}, after "
                           f"{timeout} s (last error: {error}):\n{self.logs()}")

    def logs(self, tail: int = 3000) -> str:
        parts = []
        for node in self.nodes:
            try:
                parts.append(f"--- {node.name}: {node.log.read_text()[-tail:]}")
            except OSError:
                pass
        return "\n".join(parts)

    # -- stop -----------------------------------------------------------------------------------

    def kill_node(self, node: Node) -> None:
        """Take ``node`` down at once, as a lost machine: SIGKILL to all its processes (an
        isolated node's namespace goes with its first process); it is kept for ``stop``'s
        accounting."""
        node.track()
        _signal_group(node, signal.SIGKILL)
        for p in node.alive():
            try:
                p.kill()
            except psutil.Error:
                pass
        node.proc.wait(timeout=10)
        psutil.wait_procs(node.alive(), timeout=10)
        self.nodes.remove(node)
        self.retired.append(node)

    def stop(self, grace: float = 5.0) -> list[psutil.Process]:
        """Stop every node: SIGTERM each process group (joined nodes first), SIGKILL what is
        left after ``grace`` seconds (the head's ``ray start`` can take 20 s to wind down its
        GCS by itself); return the processes started here that are still alive."""
        nodes = [*reversed(self.nodes), *self.retired]
        still = _stop_nodes(nodes, grace)
        if not still:
            shutil.rmtree(self.root, ignore_errors=True)
        return still

    def all_pids(self) -> set[int]:
        return {pid for n in [*self.nodes, *self.retired] for pid in n.seen}

    def strays(self) -> list[psutil.Process]:
        """Live processes (other than zombies) whose command line names this cluster's temp dir."""
        marker, out = str(self.root), []
        for p in psutil.process_iter():
            try:
                if p.status() != psutil.STATUS_ZOMBIE and any(marker in a for a in p.cmdline()):
                    out.append(p)
            except psutil.Error:
                continue
        return out


class NodeExited(RuntimeError):
    """A node's ``ray start`` exited while it was starting."""


def _stop_nodes(nodes: list[Node], grace: float) -> list[psutil.Process]:
    for node in nodes:
        node.track()
    for node in nodes:
        _signal_group(node, signal.SIGTERM)
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline and any(n.alive() for n in nodes):
        time.sleep(0.2)
    for node in nodes:  # whatever ignored SIGTERM, in the group or re-parented elsewhere
        _signal_group(node, signal.SIGKILL)
        for p in node.alive():
            try:
                p.kill()
            except psutil.Error:
                pass
    for node in nodes:
        try:
            node.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
    _, still = psutil.wait_procs([p for n in nodes for p in n.alive()], timeout=5)
    return still


def _signal_group(node: Node, sig: int) -> None:
    """Signal the node's process group, if it is still the node's."""
    if node.group_is_ours():
        try:
            os.killpg(node.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def _name(p: psutil.Process) -> str | None:
    try:
        return p.name()
    except psutil.Error:
        return None


def _can_connect(port: int | None) -> bool:
    if port is None:
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0

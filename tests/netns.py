"""Several machines on one: Linux network namespaces joined by a bridge, as on a LAN.

:class:`NetLab` makes a "lan" namespace holding a bridge, and one namespace per
host with its own ``eth0`` (a veth pair whose other end is a port of the
bridge) and its own address in a private test range.  Nothing is added to the
namespace the tests run in: the hosts talk only to each other, over TCP.
Processes run on a host with ``ip netns exec HOST python -m wsweep ...``.

:meth:`NetLab.cut` takes a host's bridge port down (its cable is pulled: no
packet in or out, the host's open TCP connections see nothing but silence) and
:meth:`NetLab.restore` plugs it back in.  Zenoh notices a cut host only when its
session lease runs out (about 10 s by default): only then does the router close
the session and drop the host's liveliness tokens.

Needs root and ``ip`` (Debian/Ubuntu package ``iproute2``);
:func:`unavailable` says why a machine cannot run it.  Namespaces are named
``wsw<pid>-...`` after the test process, so :meth:`NetLab.close` (always called
in fixture teardown) removes them, and a later lab removes those of a test
process that died without cleaning up.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

#: The lab's LAN: a private range that exists only inside the lab's namespaces.
SUBNET = "10.213.7"
_NAME = re.compile(r"^wsw(\d+)-")


def unavailable() -> str | None:
    """Why network-namespace tests cannot run here, or None if they can."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (run the tests as root)"
    if shutil.which("ip") is None:
        return "the 'ip' command is missing (Debian/Ubuntu: apt-get install iproute2)"
    probe = f"wsw{os.getpid()}-probe{uuid.uuid4().hex[:4]}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot create a network namespace: {made.stderr.strip()}"
    try:
        veth = subprocess.run(["ip", "-n", probe, "link", "add", "a0", "type", "veth", "peer", "name", "a1"],
                              capture_output=True, text=True)
        if veth.returncode != 0:
            return f"cannot create a veth pair: {veth.stderr.strip()}"
        bridge = subprocess.run(["ip", "-n", probe, "link", "add", "b0", "type", "bridge"],
                                capture_output=True, text=True)
        if bridge.returncode != 0:
            return f"cannot create a bridge: {bridge.stderr.strip()}"
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def ip(*args: str) -> str:
    """Run one ``ip`` command; a failure raises with its message."""
    proc = subprocess.run(["ip", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {proc.stderr.strip()}")
    return proc.stdout


def remove_stale_namespaces() -> None:
    """Delete labs' namespaces left by test processes that no longer exist."""
    for name in ip("netns", "list").split():
        match = _NAME.match(name)
        if match and not _alive(int(match.group(1))):
            _kill_inside(name)
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_inside(namespace: str) -> None:
    """SIGKILL the processes still running in one of our namespaces, by pid."""
    pids = subprocess.run(["ip", "netns", "pids", namespace], capture_output=True, text=True).stdout.split()
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


@dataclass
class Host:
    """One machine of the lab: a namespace with one address on the LAN."""

    name: str
    namespace: str
    address: str
    port: str  # its bridge port in the lan namespace
    procs: list[subprocess.Popen] = field(default_factory=list)


class NetLab:
    """A bridged LAN of hosts; use as a context manager or call :meth:`close`."""

    def __init__(self, workdir: Path):
        remove_stale_namespaces()
        self.workdir = workdir
        self.tag = f"wsw{os.getpid()}-{uuid.uuid4().hex[:4]}"
        self.lan = f"{self.tag}-lan"
        self.hosts: dict[str, Host] = {}
        self.namespaces: list[str] = []
        self._add_namespace(self.lan)
        ip("-n", self.lan, "link", "add", "br0", "type", "bridge")
        ip("-n", self.lan, "link", "set", "br0", "up")

    def __enter__(self) -> NetLab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _add_namespace(self, name: str) -> None:
        ip("netns", "add", name)
        self.namespaces.append(name)
        ip("-n", name, "link", "set", "lo", "up")

    def add_host(self, name: str) -> Host:
        """A new host on the LAN, with the next address (``.1``, ``.2``, ...)."""
        namespace = f"{self.tag}-{name}"
        address = f"{SUBNET}.{len(self.hosts) + 1}"
        port = f"p{len(self.hosts) + 1}"
        self._add_namespace(namespace)
        ip("-n", self.lan, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", namespace)
        ip("-n", self.lan, "link", "set", port, "master", "br0", "up")
        ip("-n", namespace, "addr", "add", f"{address}/24", "dev", "eth0")
        ip("-n", namespace, "link", "set", "eth0", "up")
        host = Host(name, namespace, address, port)
        self.hosts[name] = host
        return host

    def cut(self, host: Host) -> None:
        """Pull the host's cable: its bridge port goes down, no packet passes either way."""
        ip("-n", self.lan, "link", "set", host.port, "down")

    def restore(self, host: Host) -> None:
        """Plug the cable back in."""
        ip("-n", self.lan, "link", "set", host.port, "up")

    def spawn(self, host: Host, args: list[str], log: str, cwd: Path | None = None) -> subprocess.Popen:
        """Start ``python ARGS...`` on the host, output to ``workdir/LOG``."""
        out = open(self.workdir / log, "ab")  # noqa: SIM115 - the file outlives this call
        proc = subprocess.Popen(["ip", "netns", "exec", host.namespace, sys.executable, *args],
                                stdout=out, stderr=subprocess.STDOUT, cwd=cwd, start_new_session=True)
        out.close()
        host.procs.append(proc)
        return proc

    def run(self, host: Host, args: list[str], timeout: float = 60, cwd: Path | None = None
            ) -> subprocess.CompletedProcess:
        """Run ``python ARGS...`` on the host to completion, capturing its output."""
        return subprocess.run(["ip", "netns", "exec", host.namespace, sys.executable, *args],
                              capture_output=True, text=True, timeout=timeout, cwd=cwd)

    @staticmethod
    def kill(proc: subprocess.Popen, sig: int = signal.SIGKILL) -> None:
        if proc.poll() is None:
            os.killpg(proc.pid, sig)
        proc.wait(30)

    def close(self) -> None:
        """Kill every process started on the lab's hosts and delete its namespaces."""
        for host in self.hosts.values():
            for proc in host.procs:
                with contextlib.suppress(ProcessLookupError, subprocess.TimeoutExpired):
                    self.kill(proc)
        for namespace in reversed(self.namespaces):
            _kill_inside(namespace)
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True)
        self.namespaces.clear()

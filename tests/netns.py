"""A network namespace joined to the root namespace by a point-to-point link, for partition
tests: the root end is ``10.203.<n>.1``, the namespace's ``10.203.<n>.2``.

Two kinds of link, with one interface (:class:`Link`: ``exec_prefix``, ``cut``, ``restore``,
``describe``):

- :func:`veth_link`: a veth pair. :meth:`VethLink.cut` puts a FIFO of length 0 on both ends,
  so every packet is dropped both ways while the interfaces, addresses and routes stay (the
  TCP connections across the link survive a short cut, as when a switch fails).
- :func:`emulated_link`: a TUN device at each end and a forwarder process between them that
  delays and drops packets (:func:`forward`), for a link with delay and loss: ``tc netem``
  does that in the kernel, but not every kernel has it (this sandbox's has no
  ``CONFIG_NET_SCH_NETEM``), and TUN is everywhere. Cutting it drops every packet.

Both need root and ``ip`` (veth also ``tc``): :func:`unavailable` says why not. The namespace,
interfaces and forwarder are removed on the way out, whatever happened.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import heapq
import itertools
import os
import random
import select
import shutil
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

_counter = itertools.count()


def _run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run(list(args), capture_output=True, text=True, timeout=30, check=False)
    if check and res.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({res.returncode}): {res.stderr.strip()}")
    return res


def unavailable(kind: str = "veth") -> str | None:
    """Why a namespace with a ``kind`` link ("veth" or "emulated") cannot be made, or None."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "tc") if kind == "veth" else ("ip",):
        if shutil.which(tool) is None:
            return f"no {tool!r} command (iproute2)"
    if kind == "emulated" and not os.access("/dev/net/tun", os.R_OK | os.W_OK):
        return "no /dev/net/tun"
    probe = f"evoprobe{os.getpid()}"
    res = _run("ip", "netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"'ip netns add' failed: {res.stderr.strip() or res.returncode}"
    _run("ip", "netns", "del", probe, check=False)
    return None


def _free_subnet(seed: int) -> int:
    used = _run("ip", "-o", "-4", "addr", "show", check=False).stdout
    used += _run("ip", "-4", "route", "show", check=False).stdout
    for k in range(254):
        n = (seed + k) % 254 + 1
        if f"10.203.{n}." not in used:
            return n
    raise RuntimeError("no free 10.203.<n>.0/30 subnet")


class Link:
    """A namespace ``name`` and its link: ``root_if`` (``root_ip``) to ``ns_if`` (``ns_ip``)."""

    def __init__(self, tag: str) -> None:
        i, pid = next(_counter), os.getpid()
        self.name = f"evo{pid}_{i}"
        self.root_if, self.ns_if = f"ev{pid}{tag}r{i}", f"ev{pid}{tag}n{i}"
        n = _free_subnet(pid + 37 * i)
        self.root_ip, self.ns_ip = f"10.203.{n}.1", f"10.203.{n}.2"
        self.history: list[str] = []

    def exec_prefix(self) -> list[str]:
        """Prefix a command with this to run it inside the namespace."""
        return ["ip", "netns", "exec", self.name]

    def cut(self) -> None:
        """Drop every packet in both directions."""
        raise NotImplementedError

    def restore(self) -> None:
        """Undo :meth:`cut`."""
        raise NotImplementedError

    def describe(self) -> str:
        """State of both ends, for failure messages."""
        parts = [
            _run("ip", "-br", "addr", "show", "dev", self.root_if, check=False).stdout,
            _run("ip", "-s", "-br", "link", "show", "dev", self.root_if, check=False).stdout,
            _run(*self.exec_prefix(), "ip", "-br", "addr", check=False).stdout,
        ]
        return "".join(parts) + "history: " + "; ".join(self.history)


class VethLink(Link):
    def _qdisc(self, args: list[str]) -> None:
        for prefix, dev in (([], self.root_if), (self.exec_prefix(), self.ns_if)):
            if args:
                _run(*prefix, "tc", "qdisc", "replace", "dev", dev, "root", *args)
            else:
                _run(*prefix, "tc", "qdisc", "del", "dev", dev, "root", check=False)

    def cut(self) -> None:
        self._qdisc(["pfifo", "limit", "0"])
        self.history.append(f"{time.strftime('%T')} cut")

    def restore(self) -> None:
        self._qdisc([])
        self.history.append(f"{time.strftime('%T')} restored")

    def describe(self) -> str:
        qdiscs = _run("tc", "-s", "qdisc", "show", "dev", self.root_if, check=False).stdout
        return super().describe() + "\n" + qdiscs


@contextlib.contextmanager
def veth_link() -> Iterator[VethLink]:
    """A fresh namespace joined by a veth pair, both ends and the namespace's loopback up."""
    link = VethLink("v")
    ns = link.exec_prefix()
    try:
        _run("ip", "netns", "add", link.name)
        _run("ip", "link", "add", link.root_if, "type", "veth", "peer", "name", link.ns_if)
        _run("ip", "link", "set", link.ns_if, "netns", link.name)
        _run("ip", "addr", "add", f"{link.root_ip}/30", "dev", link.root_if)
        _run("ip", "link", "set", link.root_if, "up")
        _run(*ns, "ip", "addr", "add", f"{link.ns_ip}/30", "dev", link.ns_if)
        _run(*ns, "ip", "link", "set", link.ns_if, "up")
        _run(*ns, "ip", "link", "set", "lo", "up")
        yield link
    finally:
        # deleting one end of a veth pair deletes both; deleting the namespace takes its end
        _run("ip", "link", "del", link.root_if, check=False)
        _run("ip", "netns", "del", link.name, check=False)


class EmulatedLink(Link):
    """The forwarder (a child process) takes ``set LOSS DELAY_S`` lines on its stdin."""

    proc: subprocess.Popen
    loss, delay_s = 0.0, 0.0

    def _set(self, loss: float, delay_s: float, what: str) -> None:
        assert self.proc.stdin is not None
        if self.proc.poll() is not None:
            raise RuntimeError(f"the link forwarder exited ({self.proc.returncode})")
        self.proc.stdin.write(f"set {loss} {delay_s}\n".encode())
        self.proc.stdin.flush()
        self.history.append(f"{time.strftime('%T')} {what}")

    def impair(self, delay_s: float, loss: float) -> None:
        """Delay every packet ``delay_s`` and drop each with probability ``loss``, both ways."""
        self.loss, self.delay_s = loss, delay_s
        self._set(loss, delay_s, f"delay {delay_s * 1000:.0f}ms loss {loss:.0%}")

    def cut(self) -> None:
        self._set(1.0, self.delay_s, "cut")

    def restore(self) -> None:
        self._set(self.loss, self.delay_s, "restored")

    def stats(self) -> dict[str, int]:
        """What the forwarder has carried and dropped so far."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(b"stats\n")
        self.proc.stdin.flush()
        words = self.proc.stdout.readline().decode().split()
        return {k: int(v) for k, v in zip(words[::2], words[1::2], strict=True)}

    def describe(self) -> str:
        with contextlib.suppress(Exception):
            return super().describe() + f"\nforwarder: {self.stats()}"
        return super().describe()


@contextlib.contextmanager
def emulated_link(seed: int = 0) -> Iterator[EmulatedLink]:
    """A fresh namespace joined by two TUN devices and a forwarder (no delay or loss yet)."""
    link = EmulatedLink("t")
    ns = link.exec_prefix()
    try:
        _run("ip", "netns", "add", link.name)
        forwarder_args = [link.name, link.root_if, link.ns_if, str(seed)]
        link.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "forward", *forwarder_args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        assert link.proc.stdout is not None
        ready = link.proc.stdout.readline().decode().strip()
        if ready != "ready":
            rest = link.proc.stdout.read().decode() if link.proc.poll() is not None else ""
            raise RuntimeError(f"the link forwarder did not start: {ready} {rest}".strip())
        _run("ip", "addr", "add", link.root_ip, "peer", f"{link.ns_ip}/32", "dev", link.root_if)
        _run("ip", "link", "set", link.root_if, "up")
        _run(*ns, "ip", "addr", "add", link.ns_ip, "peer", f"{link.root_ip}/32", "dev", link.ns_if)
        _run(*ns, "ip", "link", "set", link.ns_if, "up")
        _run(*ns, "ip", "link", "set", "lo", "up")
        yield link
    finally:
        proc = getattr(link, "proc", None)
        if proc is not None:  # closing its stdin ends it; its TUN devices go with it
            with contextlib.suppress(Exception):
                proc.communicate(timeout=10)
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        _run("ip", "netns", "del", link.name, check=False)


# ----------------------------------------------------------------------- the forwarder
TUNSETIFF = 0x400454CA
IFF_TUN, IFF_NO_PI = 0x0001, 0x1000
CLONE_NEWNET = 0x40000000


def _open_tun(name: str) -> int:
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TUN | IFF_NO_PI))
    return fd


def forward(netns: str, root_if: str, ns_if: str, seed: int) -> None:
    """Create ``root_if`` here and ``ns_if`` in namespace ``netns`` and carry IP packets
    between them, each delayed and perhaps dropped as the last ``set LOSS DELAY_S`` line on
    stdin says, until stdin closes; a ``stats`` line prints what it carried and dropped."""
    root_fd = _open_tun(root_if)
    libc = ctypes.CDLL(None, use_errno=True)
    ns_file = os.open(f"/run/netns/{netns}", os.O_RDONLY)
    if libc.setns(ns_file, CLONE_NEWNET) != 0:
        raise OSError(ctypes.get_errno(), f"setns {netns}")
    ns_fd = _open_tun(ns_if)
    print("ready", flush=True)
    rng = random.Random(seed)
    loss, delay_s = 0.0, 0.0
    other = {root_fd: ns_fd, ns_fd: root_fd}
    due: list[tuple[float, int, int, bytes]] = []  # (time, order, destination fd, packet)
    order = itertools.count()
    counts = {"forwarded": 0, "dropped": 0}
    stdin = sys.stdin.fileno()
    while True:
        timeout = max(0.0, due[0][0] - time.monotonic()) if due else None
        readable, _, _ = select.select([stdin, root_fd, ns_fd], [], [], timeout)
        for fd in readable:
            if fd == stdin:
                line = os.read(stdin, 4096).decode()
                if not line:
                    return
                for cmd in line.splitlines():
                    if cmd == "stats":
                        print(" ".join(f"{k} {v}" for k, v in counts.items()), flush=True)
                    else:
                        _, loss_s, delay = cmd.split()
                        loss, delay_s = float(loss_s), float(delay)
                continue
            while True:
                try:
                    packet = os.read(fd, 65536)
                except BlockingIOError:
                    break
                if loss and rng.random() < loss:
                    counts["dropped"] += 1
                    continue
                heapq.heappush(due, (time.monotonic() + delay_s, next(order), other[fd], packet))
        now = time.monotonic()
        while due and due[0][0] <= now:
            _, _, fd, packet = heapq.heappop(due)
            with contextlib.suppress(OSError):  # the device is down: the packet is lost
                os.write(fd, packet)
                counts["forwarded"] += 1


if __name__ == "__main__" and len(sys.argv) == 6 and sys.argv[1] == "forward":
    forward(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))

"""Opening Zenoh sessions for master and workers: the key space and the session config.

Keys of run R: ``evo/R/next`` (the master's job queryable: workers pull), ``evo/R/result``
(results, BLOCK), ``evo/R/heartbeat`` (a worker still on a job), ``evo/R/front`` (the live bar
set), ``evo/R/config`` (queryable: the run's resolved config), ``evo/R/workers/<id>/<claim>``
(liveliness tokens, one claim per worker process).

Keys of campaign C: ``evo/campaign/C/current`` (the campaign master's queryable: which run is
being served, or that the campaign is finished) and ``evo/campaign/C/workers/<id>/<claim>``
(liveliness tokens of the workers following it). Its runs are ordinary runs with run ids
``C-1``, ``C-2``...

A ``--zenoh-config`` file is loaded as is (TLS, user/password, access control pass through);
explicit endpoints and the mode are then set on top, and multicast scouting is off unless the
file turns it on, so nothing leaves the endpoints a user named.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh
from evo_iupg.common.core.errors import BadInput


def checked_id(what: str, value: str) -> None:
    """A run or campaign id names a key space: non-empty, no key-expression characters."""
    if not value or set("/*$?#") & set(value):
        raise BadInput(f"{what} {value!r}: must be non-empty without / * $ ? #")


class WorkerKeys:
    """Liveliness tokens: ``<prefix>/workers/<id>/<claim>``. Each worker process declares its
    own claim under its id, so two processes started with one id hold two keys that a
    liveliness get tells apart (one key held twice answers once). Subclasses give ``prefix``."""

    prefix: str

    def worker(self, worker_id: str, claim: str) -> str:
        return f"{self.prefix}/workers/{worker_id}/{claim}"

    def worker_claims(self, worker_id: str) -> str:
        return f"{self.prefix}/workers/{worker_id}/*"

    @property
    def workers(self) -> str:
        return f"{self.prefix}/workers/*/*"


@dataclass(frozen=True)
class Keys(WorkerKeys):
    run_id: str

    def __post_init__(self) -> None:
        checked_id("--run-id", self.run_id)

    @property
    def prefix(self) -> str:
        return f"evo/{self.run_id}"

    @property
    def next(self) -> str:
        return f"{self.prefix}/next"

    @property
    def result(self) -> str:
        return f"{self.prefix}/result"

    @property
    def heartbeat(self) -> str:
        return f"{self.prefix}/heartbeat"

    @property
    def front(self) -> str:
        return f"{self.prefix}/front"

    @property
    def config(self) -> str:
        return f"{self.prefix}/config"

    @property
    def failure(self) -> str:
        return f"{self.prefix}/failure"


@dataclass(frozen=True)
class CampaignKeys(WorkerKeys):
    """The key space of a campaign: which of its runs is current, who follows it."""

    campaign_id: str

    def __post_init__(self) -> None:
        checked_id("campaign id", self.campaign_id)

    @property
    def prefix(self) -> str:
        return f"evo/campaign/{self.campaign_id}"

    @property
    def current(self) -> str:
        return f"{self.prefix}/current"

    def run_keys(self, index: int) -> Keys:
        """The keys of the campaign's run number ``index`` (1-based)."""
        return Keys(f"{self.campaign_id}-{index}")


def session_config(
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
    lease_ms: int | None = None,
) -> zenoh.Config:
    if config_file is not None:
        try:
            config = zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # zenoh reports parse errors as a generic exception
            raise BadInput(f"--zenoh-config {config_file}: {zenoh_message(exc)}") from None
    else:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", json.dumps(mode))
    for endpoint in listen or []:
        checked_endpoint(endpoint, listening=True)
    for endpoint in connect or []:
        checked_endpoint(endpoint)
    try:
        if listen is not None:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect is not None:
            config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as exc:
        raise BadInput(f"bad endpoint in {listen or connect}: {zenoh_message(exc)}") from None
    if lease_ms is not None:
        config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if config_file is not None:
        _check_named_files(config, config_file)
    return config


#: the files a config may name (TLS, the password dictionary): a missing one makes a listening
#: session fail with a message that does not say which, and a client retry for ever
NAMED_FILES = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
    "transport/auth/usrpwd/dictionary_file",
)


def _check_named_files(config: zenoh.Config, config_file: Path) -> None:
    """Every file the config names that the session will read: the TLS files only when one of
    its endpoints is TLS (or QUIC); over TCP Zenoh never opens them."""
    endpoints = [
        *json.loads(config.get_json("listen/endpoints") or "[]"),
        *json.loads(config.get_json("connect/endpoints") or "[]"),
    ]
    secure = any(str(e).startswith(("tls/", "quic/")) for e in endpoints)
    for key in NAMED_FILES:
        if "/tls/" in key and not secure:
            continue
        path = json.loads(config.get_json(key))
        if isinstance(path, str) and not Path(path).is_file():
            raise BadInput(f"--zenoh-config {config_file}: {key}: no such file {path}")


#: the protocols whose address is host:port; a client's session retries a bad one for ever
#: without a word, so it is refused before
HOST_PORT_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
#: every link protocol Zenoh has; a client's session retries any other for ever as well
LINK_PROTOCOLS = HOST_PORT_PROTOCOLS | {"unixsock-stream", "unixpipe", "serial", "vsock"}
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+(%[\w.-]+)?\]|[^\s/:\[\]]+):(\d{1,5})$")


def checked_endpoint(endpoint: str, listening: bool = False) -> None:
    """``tcp/host:port`` and the like, or BadInput saying how to write it. A port must be
    1-65535 (0, any free port, only where the session listens); a protocol Zenoh has no link
    for is refused. Other protocols' addresses, and what follows ``?`` or ``#`` (metadata,
    link options), are left to Zenoh."""
    protocol, slash, address = endpoint.partition("/")
    protocol = protocol.removesuffix(":")  # tcp://host:port, as in a URL
    address = re.split(r"[?#]", address, maxsplit=1)[0]
    if not slash:
        return  # no protocol at all: Zenoh says so itself
    if protocol not in LINK_PROTOCOLS:
        raise BadInput(
            f"bad endpoint {endpoint!r}: no link protocol {protocol!r} "
            f"(Zenoh's: {', '.join(sorted(LINK_PROTOCOLS))})"
        )
    if protocol not in HOST_PORT_PROTOCOLS:
        return  # another protocol's address: left to Zenoh
    match = _HOST_PORT.match(address)
    lowest = 0 if listening else 1
    if match is None or not lowest <= int(match.group(3)) <= 65535:
        raise BadInput(
            f"bad endpoint {endpoint!r}: write it as {protocol}/HOST:PORT with a port of "
            f"{lowest}-65535, e.g. {protocol}/127.0.0.1:7447"
        )


#: a session still without a link (a worker also: without a master of its run) says so after
#: this long, and again every NOTE_EVERY_S: a wrong endpoint, certificate, password or run id
#: otherwise looks exactly like a master that is not up yet
NOTE_AFTER_S = 10.0
NOTE_EVERY_S = 60.0
NO_LINK_ADVICE = (
    "If the master is up, check the endpoint, the TLS certificate (its name must be the host's) "
    "and the password"
)


class Patience:
    """When a wait has gone on long enough to say so: NOTE_AFTER_S after its start, then every
    NOTE_EVERY_S. A new instance per wait."""

    def __init__(self) -> None:
        self.since: float | None = None
        self._next = 0.0

    def due(self) -> bool:
        now = time.monotonic()
        if self.since is None:
            self.since, self._next = now, now + NOTE_AFTER_S
        if now < self._next:
            return False
        self._next = now + NOTE_EVERY_S
        return True

    def waited_s(self) -> float:
        return 0.0 if self.since is None else time.monotonic() - self.since


def open_session(config: zenoh.Config) -> zenoh.Session:
    try:
        return zenoh.open(config)
    except Exception as exc:
        raise BadInput(f"cannot open a zenoh session: {zenoh_message(exc)}") from None


_RUST_PLACE = re.compile(r"\s+at \S+\.rs:\d+\.?")  # where in zenoh's Rust sources it arose
_DEBUG_MESSAGE = re.compile(r'Message \{ msg: "((?:[^"\\]|\\.)*)"')  # a Rust Debug string


def zenoh_message(exc: BaseException) -> str:
    """A zenoh error as one line for a user: its message, without the Rust source locations
    and debug wrappers zenoh appends."""
    text = str(exc)
    wrapped = _DEBUG_MESSAGE.search(text)
    if wrapped:
        try:  # the Debug form escapes quotes, backslashes and newlines as JSON does
            text = json.loads(f'"{wrapped.group(1)}"')
        except ValueError:
            text = wrapped.group(1)
    return " ".join(_RUST_PLACE.sub("", text).split()) or type(exc).__name__

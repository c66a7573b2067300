"""The one place a ``zenoh.Config`` is built: mode, endpoints, scouting, TLS and access control.

Every process of the fleet (router, agents, bridges, simulated robots, recorder) gets its configuration
from :func:`build_config`. Multicast scouting is always off: processes find each other through explicit
endpoints only (the fleet's router), which keeps parallel fleets and tests on one machine apart.

For a secured deployment, :class:`TlsSettings` maps one-to-one onto Zenoh's ``transport.link.tls`` and
``access_control`` is passed through unchanged (Zenoh validates it; the router enforces it). Endpoints then
use ``tls/host:port``; with mutual TLS every side sets ``enable_mtls`` and its own certificate and key.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from agent.errors import ConfigError
from agent.files import MAX_YAML_DEPTH, read_text_file

if TYPE_CHECKING:
    import zenoh

Mode = Literal["client", "peer", "router"]
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/[^\s]+$")
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


HOST_PORT_RE = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>[0-9]{1,5})$")


def check_endpoint(endpoint: str) -> str:
    """``endpoint`` if it is ``proto/host:port`` (``tcp/127.0.0.1:7447``) with a port of 1-65535 (or a
    ``unixsock-stream`` path), else ``ValueError``. Zenoh's own options after ``#`` or ``?`` are kept."""
    if not ENDPOINT_RE.match(endpoint):
        raise ValueError(f"{endpoint!r} is not a Zenoh endpoint like tcp/127.0.0.1:7447 or tls/host:7447")
    proto, _, rest = endpoint.partition("/")
    if proto == "unixsock-stream":
        return endpoint
    address = re.split(r"[#?]", rest, maxsplit=1)[0]
    m = HOST_PORT_RE.match(address)
    if m is None or not 0 < int(m["port"]) < 65536:
        raise ValueError(f"{endpoint!r}: the address must be host:port with a port from 1 to 65535")
    if re.fullmatch(r"[0-9.]+", m["host"]) and not _ipv4(m["host"]):
        raise ValueError(f"{endpoint!r}: {m['host']} is not an IPv4 address")
    return endpoint


def _ipv4(host: str) -> bool:
    parts = host.split(".")
    return len(parts) == 4 and all(p.isdigit() and int(p) < 256 for p in parts)


def zenoh_reason(exc: Exception) -> str:
    """Zenoh's error text without the source locations it appends (`` at /path/file.rs:NN``)."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).strip()


class TlsSettings(BaseModel):
    """Zenoh's ``transport.link.tls``: file paths of PEM certificates and keys, and mutual TLS."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    root_ca_certificate: Path | None = Field(default=None, description="CA that signed the peer's certificate")
    listen_certificate: Path | None = Field(default=None, description="this side's certificate when listening")
    listen_private_key: Path | None = Field(default=None, description="its private key")
    connect_certificate: Path | None = Field(default=None, description="this side's certificate when connecting")
    connect_private_key: Path | None = Field(default=None, description="its private key")
    enable_mtls: bool = Field(default=False, description="both sides present certificates (mutual TLS)")
    verify_name_on_connect: bool = Field(default=True, description="check the server's name against its certificate")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"enable_mtls": self.enable_mtls, "verify_name_on_connect": self.verify_name_on_connect}
        for name in (
            "root_ca_certificate",
            "listen_certificate",
            "listen_private_key",
            "connect_certificate",
            "connect_private_key",
        ):
            value = getattr(self, name)
            if value is not None:
                out[name] = str(value)
        return out


class ZenohSettings(BaseModel):
    """The fleet file's ``zenoh`` section.

    ``router``: the endpoints the fleet's router listens on; every other process connects to them.
    ``mode``: how agents, bridges and simulated robots join (``client``: everything through the router;
    ``peer``: they may also talk directly once they know each other). ``tls`` and ``access_control``: see
    the module docstring (``access_control`` goes to the router only).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    router: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    mode: Literal["client", "peer"] = "client"
    tls: TlsSettings | None = None
    access_control: dict[str, Any] | None = None

    @field_validator("router")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("at least one router endpoint is needed")
        return [check_endpoint(e) for e in v]


def config_dict(
    mode: Mode,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    tls: TlsSettings | None = None,
    access_control: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON form of a session's configuration (see :func:`build_config`)."""
    cfg: dict[str, Any] = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": mode != "client"}},
        "connect": {
            "endpoints": [check_endpoint(e) for e in connect or []],
            # one opening attempt waits up to 1 s (agent.transport retries, stoppable); a session that
            # loses its router later keeps retrying by itself and reconnects when it returns
            "timeout_ms": 1000,
            "exit_on_failure": False,
            "retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
        },
        "listen": {"endpoints": [check_endpoint(e) for e in listen or []]},
    }
    if tls is not None:
        cfg["transport"] = {"link": {"tls": tls.to_json()}}
    if access_control is not None:
        cfg["access_control"] = access_control
    return cfg


def build_config(
    mode: Mode,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    tls: TlsSettings | None = None,
    access_control: dict[str, Any] | None = None,
    source: str = "zenoh",
) -> zenoh.Config:
    """A ``zenoh.Config`` for ``mode``; :class:`ConfigError` naming ``source`` if Zenoh refuses it."""
    import zenoh

    try:
        cfg = config_dict(mode, connect=connect, listen=listen, tls=tls, access_control=access_control)
        return zenoh.Config.from_json5(json.dumps(cfg))
    except (ValueError, zenoh.ZError) as exc:
        raise ConfigError(source, [f"zenoh: {exc}"]) from None


def node_config(settings: ZenohSettings, connect: list[str] | None = None, source: str = "zenoh") -> zenoh.Config:
    """Configuration of an agent, bridge, simulated fleet or recorder: joins the fleet's router."""
    return build_config(settings.mode, connect=connect or settings.router, tls=settings.tls, source=source)


def router_config(
    settings: ZenohSettings, listen: list[str] | None = None, source: str = "zenoh", connect: list[str] | None = None
) -> zenoh.Config:
    """Configuration of the fleet's router: listens on ``settings.router`` (or ``listen``), enforces access control;
    ``connect``: the other routers of a fleet spread over several (each link kept up, re-established when lost)."""
    return build_config(
        "router",
        connect=connect,
        listen=listen or settings.router,
        tls=settings.tls,
        access_control=settings.access_control,
        source=source,
    )


def json5_depth_problem(text: str, limit: int) -> str | None:
    """``nested more than LIMIT levels deep (line N)`` when ``text``'s brackets nest deeper than ``limit``
    (strings and comments skipped), else ``None``."""
    depth, line, i, n = 0, 1, 0, len(text)
    while i < n:
        c = text[i]
        if c in "\"'":
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            line += text.count("\n", i, j)
            i = j
        elif text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j - 1
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 1
            line += text.count("\n", i, j)
            i = j
        elif c == "\n":
            line += 1
        elif c in "[{":
            depth += 1
            if depth > limit:
                return f"nested more than {limit} levels deep (line {line})"
        elif c in "]}":
            depth -= 1
        i += 1
    return None


def load_zenoh_file(path: Path) -> zenoh.Config:
    """A Zenoh configuration file (JSON5, as ``configs/zenoh/*.json5``), checked by Zenoh itself.

    Multicast scouting is forced off whatever the file says.
    """
    import zenoh

    text = read_text_file(path, ConfigError)
    problem = json5_depth_problem(text, MAX_YAML_DEPTH)
    if problem is not None:  # Zenoh's parser recurses: 100,000 levels overflow its stack (SIGSEGV)
        raise ConfigError(str(path), [problem])
    try:
        cfg = zenoh.Config.from_json5(text)
        cfg.insert_json5("scouting/multicast/enabled", "false")
    except zenoh.ZError as exc:
        raise ConfigError(str(path), [f"zenoh: {exc}"]) from None
    return cfg

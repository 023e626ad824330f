"""Zenoh session configuration for every deploy process: a json5 file, endpoints, and the rules we enforce.

Every deploy CLI takes ``--zenoh-config FILE`` (a Zenoh json5 config: TLS, mutual TLS and access control;
the shipped ones are in ``deploy/zenoh/``) and ``--listen`` / ``--connect`` endpoints that replace the
file's. Whatever the file says, three rules hold (:func:`build_config`):

* multicast scouting is off, so a session talks only to the endpoints it is given;
* no wildcard listen address (``0.0.0.0``, ``[::]``): listen on 127.0.0.1 or a named interface address;
* relative certificate and key paths in ``transport/link/tls`` are resolved against the config file's
  folder, and must exist (else one line naming the file).

Without a file and without endpoints a session listens on ``tcp/127.0.0.1:<default port>``.

Calling loop (each CLI)::

    add_zenoh_args(parser)                                   # --zenoh-config, --listen, --connect
    options = ZenohOptions.from_args(args)
    session = zenoh.open(build_config(options, default_listen=("tcp/127.0.0.1:7447",)))
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deploy.cli import CliError

#: The default endpoint of a robot process (runners and tools connect to it).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: Keys of ``transport/link/tls`` that name files.
TLS_FILE_KEYS = ("root_ca_certificate", "listen_private_key", "listen_certificate", "connect_private_key",
                 "connect_certificate")
_WILDCARD = re.compile(r"^[a-z0-9]+/(0\.0\.0\.0|\[::\]|::|\*)(:|$)")
SHIPPED_DIR = Path(__file__).resolve().parent / "zenoh"


@dataclass(frozen=True)
class ZenohOptions:
    """Where a session's config comes from: an optional json5 file and endpoint overrides."""

    config_file: Path | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohOptions:
        return cls(config_file=Path(args.zenoh_config) if args.zenoh_config else None,
                   listen=tuple(args.listen), connect=tuple(args.connect))


def add_zenoh_args(parser: argparse.ArgumentParser, *, per_robot: bool = False) -> None:
    """Add ``--zenoh-config``, ``--listen`` and ``--connect`` to a CLI (``per_robot``: configs repeatable)."""
    parser.add_argument("--zenoh-config", metavar="FILE", action="append" if per_robot else "store",
                        default=[] if per_robot else None,
                        help="Zenoh json5 config (TLS, mTLS, access control; see deploy/zenoh/)"
                        + ("; once per --robot, in order" if per_robot else ""))
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="listen endpoint, e.g. tls/127.0.0.1:7447 (repeatable; replaces the file's)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="endpoint of a peer to connect to (repeatable; replaces the file's)")


def _check_endpoints(endpoints: Sequence[str], what: str) -> list[str]:
    out = []
    for ep in endpoints:
        if not isinstance(ep, str) or "/" not in ep:
            raise CliError(f"{what} endpoint {ep!r} must look like tcp/127.0.0.1:7447 or tls/host:port")
        if what == "listen" and _WILDCARD.match(ep):
            raise CliError(f"listen endpoint {ep} is a wildcard address: listen on 127.0.0.1 or on the "
                           f"robot's own interface address")
        out.append(ep)
    return out


def build_config(options: ZenohOptions, *, default_listen: Sequence[str] = (DEFAULT_ENDPOINT,)) -> Any:
    """A ``zenoh.Config`` from ``options`` with the module's rules applied (:class:`CliError` if broken)."""
    import zenoh

    if options.config_file is not None:
        path = options.config_file
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise CliError(f"zenoh config {path} cannot be read ({exc.strerror})") from None
        try:
            cfg = zenoh.Config.from_json5(text)
        except Exception as exc:  # zenoh.ZError: syntax or unknown key
            raise CliError(f"zenoh config {path} is invalid ({' '.join(str(exc).split())})") from None
        _resolve_tls(cfg, path)
    else:
        cfg = zenoh.Config()
    listen = list(options.listen) or (_file_endpoints(cfg, "listen") if options.config_file else [])
    connect = list(options.connect) or (_file_endpoints(cfg, "connect") if options.config_file else [])
    if not listen and not connect:
        listen = list(default_listen)
    cfg.insert_json5("listen/endpoints", json.dumps(_check_endpoints(listen, "listen")))
    cfg.insert_json5("connect/endpoints", json.dumps(_check_endpoints(connect, "connect")))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 1000,
                                                  "period_increase_factor": 2}))
    return cfg


def _file_endpoints(cfg: Any, which: str) -> list[str]:
    """The file's plain endpoint list; Zenoh's per-mode default map (``{"router": …, "peer": …}``, which
    listens on wildcard addresses) counts as not set."""
    value = json.loads(cfg.get_json(f"{which}/endpoints") or "[]")
    return list(value) if isinstance(value, list) else []


def _resolve_tls(cfg: Any, path: Path) -> None:
    tls = json.loads(cfg.get_json("transport/link/tls") or "{}")
    changed = False
    for key in TLS_FILE_KEYS:
        value = tls.get(key)
        if value is None:
            continue
        p = Path(value)
        if not p.is_absolute():
            p = (path.parent / p).resolve()
        if not p.is_file():
            raise CliError(f"zenoh config {path}: transport/link/tls/{key} {p} does not exist")
        tls[key], changed = str(p), True
    if changed:
        cfg.insert_json5("transport/link/tls", json.dumps(tls))


def shipped_config(name: str) -> Path:
    """Path of a config shipped in ``deploy/zenoh/`` (``robot-go2.json5`` …)."""
    p = SHIPPED_DIR / name
    if not p.is_file():
        raise CliError(f"no shipped zenoh config {name} (have {', '.join(sorted(q.name for q in SHIPPED_DIR.iterdir()))})")
    return p


__all__ = ["DEFAULT_ENDPOINT", "SHIPPED_DIR", "ZenohOptions", "add_zenoh_args", "build_config", "shipped_config"]

"""Install over Zenoh: each runner serves ``penalty/<robot>/bundle``, a queryable that takes a bundle's tar
bytes as the query payload, installs them into the robot's store (verify, version check, atomic write,
record) and answers with one line. A refusal is an error reply and a line in the store's ``install.log``
and on the runner's stderr; an install swaps the running policy at the next safe state.

Calling loop::

    queryable = serve_bundles(bridge, "go2", store, public_key, runner)      # runner side
    accepted, line = push_bundle(options, "go2", tar_bytes, timeout_s=10)    # operator side (own session)
    accepted, line = push_on(bridge, "go2", tar_bytes)                        # over an open session
"""

from __future__ import annotations

import sys
import time
from typing import Any, Protocol

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from deploy.bridge import PREFIX, ZenohBridge
from deploy.cli import CliError
from deploy.install import BundleStore
from deploy.manifest import BundleError
from deploy.verify import MAX_BUNDLE_BYTES, Bundle
from deploy.zenoh_config import ZenohOptions, build_config


class BundleTaker(Protocol):
    """What takes an installed bundle: swap now if safe (True) or at the next safe state (False)."""

    def offer_bundle(self, bundle: Bundle) -> bool: ...


def bundle_key(robot: str) -> str:
    return f"{PREFIX}/{robot}/bundle"


def serve_bundles(bridge: ZenohBridge, robot: str, store: BundleStore, public_key: Ed25519PublicKey,
                  taker: BundleTaker) -> Any:
    """Declare the bundle queryable of ``robot`` on ``bridge``'s session; returns it (undeclare to stop)."""
    def on_query(query: Any) -> None:
        try:
            payload = query.payload
            data = b"" if payload is None else payload.to_bytes()
            if not data:
                raise BundleError("empty bundle payload")
            if len(data) > MAX_BUNDLE_BYTES:
                raise BundleError(f"bundle payload is larger than {MAX_BUNDLE_BYTES} bytes")
            record = store.install(data, public_key)
            now = taker.offer_bundle(store.load_installed(public_key))
            line = (f"installed {robot} v{record.version} (key {record.key_id}); "
                    f"{'active now' if now else 'active at the next safe state'}")
            query.reply(bundle_key(robot), line.encode("utf-8"))
        except BundleError as exc:
            print(f"runner {robot}: bundle refused: {exc}", file=sys.stderr, flush=True)
            query.reply_err(f"refused: {exc}".encode())
        except Exception as exc:  # never raise into Zenoh's thread; answer instead
            query.reply_err(f"refused: internal error {type(exc).__name__}: {exc}".encode())

    return bridge.session.declare_queryable(bundle_key(robot), on_query)


def push_on(bridge: ZenohBridge, robot: str, data: bytes, *, timeout_s: float = 10.0) -> tuple[bool, str]:
    """Send a bundle to ``robot``'s runner over an open session and wait for its answer: (installed?, line).
    The query is re-sent only while no runner has answered at all (it has not reached one yet)."""
    if len(data) > MAX_BUNDLE_BYTES:
        raise CliError(f"bundle is larger than {MAX_BUNDLE_BYTES} bytes")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in bridge.session.get(bundle_key(robot), payload=data, timeout=max(0.1, deadline - time.monotonic())):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes().decode("utf-8", "replace")
            return False, reply.err.payload.to_bytes().decode("utf-8", "replace")
        time.sleep(0.05)
    raise CliError(f"no runner answered on {bundle_key(robot)} within {timeout_s} s")


def push_bundle(options: ZenohOptions, robot: str, data: bytes, *, timeout_s: float = 10.0) -> tuple[bool, str]:
    """Open an operator session, send a bundle to ``robot``'s runner, wait for its answer."""
    with ZenohBridge(build_config(options, default_listen=())) as bridge:
        return push_on(bridge, robot, data, timeout_s=timeout_s)


__all__ = ["BundleTaker", "bundle_key", "push_bundle", "push_on", "serve_bundles"]

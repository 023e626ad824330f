"""``python -m deploy.bundle``: keys, export, verification, install and revocation of policy bundles.

    keygen  --out DIR (--passphrase-file F | --no-passphrase) [--force]
    export  --member POOL/<role>-<id> --key K [--passphrase-file F] --version N --out B.tar [--config RUN.yaml]
    verify  --bundle B --pubkey P [--robot R] [--revoked FILE]
    info    --bundle B                                        (manifest; signature not checked)
    install --bundle B --pubkey P --store DIR [--robot R]     (local; refuses anything not newer)
    revoke  --key-id ID --store DIR [--reason TEXT]
    push    --bundle B --robot R [--zenoh-config F] [--connect EP]   (install over Zenoh: the runner's
            bundle queryable verifies, installs and swaps at a safe state; its answer is printed)

Bad input, a refused bundle or a refused install is one line on stderr and exit 2; nothing already written
is overwritten (``--force`` for keygen/export outputs). The modules: :mod:`deploy.manifest`,
:mod:`deploy.keys`, :mod:`deploy.export`, :mod:`deploy.verify`, :mod:`deploy.install`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from configs.loader import load
from configs.schema import RunConfig
from deploy.cli import CliError, Parser, positive, run
from deploy.export import export_bundle, read_pool_member
from deploy.install import BundleStore
from deploy.keys import (
    generate_keypair,
    key_id,
    load_private_key,
    load_public_key,
    load_revocations,
    read_passphrase,
    revoke,
)
from deploy.manifest import ACTIVATIONS, ROBOTS
from deploy.verify import inspect_bundle, load_bundle
from deploy.zenoh_config import add_zenoh_args


def _fields_arg(text: str) -> list[str]:
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text(encoding="utf-8")
        except OSError as exc:
            raise argparse.ArgumentTypeError(f"cannot read field list {text[1:]}: {exc.strerror}") from None
    return [f.strip() for f in re.split(r"[,\s]+", text) if f.strip()]


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.bundle", description="Keys, export, verify, install and push policy bundles.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=Parser)
    k = sub.add_parser("keygen", help="create an Ed25519 signing key pair")
    k.add_argument("--out", required=True, help="key directory (signing_key.pem, signing_key.pub.pem)")
    g = k.add_mutually_exclusive_group(required=True)
    g.add_argument("--passphrase-file", help="encrypt the private key with the first line of this file (mode 600)")
    g.add_argument("--no-passphrase", action="store_true", help="store the private key unencrypted")
    k.add_argument("--force", action="store_true", help="replace existing key files")
    e = sub.add_parser("export", help="bundle a finished pool member")
    e.add_argument("--member", required=True, help="POOL_DIR/<role>-<id> (without extension)")
    e.add_argument("--key", required=True, help="private key PEM (or key directory)")
    e.add_argument("--passphrase-file", help="passphrase of an encrypted private key")
    e.add_argument("--version", required=True, type=positive(int), help="bundle version (robots install only newer)")
    e.add_argument("--config", help="the run's config YAML (default: the run directory's config.yaml)")
    e.add_argument("--out", required=True, help="bundle path ending in .tar (or a directory)")
    e.add_argument("--force", action="store_true", help="replace an existing --out")
    e.add_argument("--activation", choices=ACTIVATIONS, help="hidden activation (default: metadata or tanh)")
    e.add_argument("--actor-prefix", help="tensor prefix of the actor, e.g. model.actor")
    e.add_argument("--obs-fields", type=_fields_arg, help="comma-separated frame column names, or @FILE")
    v = sub.add_parser("verify", help="verify a bundle's signature, hashes and tensors")
    v.add_argument("--bundle", required=True)
    v.add_argument("--pubkey", required=True, help="public key PEM (or key directory)")
    v.add_argument("--robot", choices=ROBOTS, help="also check it is for this robot")
    v.add_argument("--revoked", help="revocation list (revoked.json)")
    i = sub.add_parser("info", help="print a bundle's manifest (signature not checked)")
    i.add_argument("--bundle", required=True)
    n = sub.add_parser("install", help="verify and install a bundle into a robot's store (monotonic versions)")
    n.add_argument("--bundle", required=True)
    n.add_argument("--pubkey", required=True)
    n.add_argument("--store", required=True, help="the robot's store directory")
    n.add_argument("--robot", choices=ROBOTS, help="the store's robot (required for a new store)")
    r = sub.add_parser("revoke", help="add a signing key id to a store's revocation list")
    r.add_argument("--key-id", required=True)
    r.add_argument("--store", required=True)
    r.add_argument("--reason", default="")
    u = sub.add_parser("push", help="install a bundle on a running robot over Zenoh")
    u.add_argument("--bundle", required=True)
    u.add_argument("--robot", required=True, choices=ROBOTS)
    u.add_argument("--timeout", type=positive(), default=10.0, help="seconds to wait for the answer (default 10)")
    add_zenoh_args(u)
    return p


def _run_config(args: argparse.Namespace) -> RunConfig:
    path = Path(args.config) if args.config else Path(args.member).resolve().parent.parent / "config.yaml"
    if not path.is_file():
        raise CliError(f"no run config at {path}: give --config (the run's config.yaml)")
    return load(RunConfig, path)


def check_head(member, cfg: RunConfig) -> None:
    """Refuse a member whose recorded action head is not the one its run trained (a pool written before heads
    were recorded says nothing, which reads as categorical: exporting it as such would change the policy)."""
    want = "hazard" if member.role == "responder" and cfg.learner.responder_head == "hazard" else "categorical"
    got = str(member.metadata.get("head", "categorical"))
    if got != want:
        raise CliError(f"pool member {member.key} records a {got} action head but its run config trains a {want} "
                       f"head (learner.responder_head); give the run's own --config, or export from a pool "
                       f"written by this version")


def _main(args: argparse.Namespace) -> int:
    if args.cmd == "keygen":
        passphrase = None if args.no_passphrase else read_passphrase(args.passphrase_file)
        pair = generate_keypair(args.out, passphrase=passphrase, force=args.force)
        enc = "unencrypted" if passphrase is None else "passphrase-encrypted"
        print(f"wrote {pair.private} ({enc}) and {pair.public} (key id {key_id(load_public_key(pair.public))})")
    elif args.cmd == "export":
        passphrase = read_passphrase(args.passphrase_file) if args.passphrase_file else None
        key = load_private_key(args.key, passphrase)
        member = read_pool_member(args.member)
        cfg = _run_config(args)
        check_head(member, cfg)
        m = export_bundle(member, key, args.out, env=cfg.env, version=args.version, force=args.force,
                          activation=args.activation, actor_prefix=args.actor_prefix, fields=args.obs_fields,
                          estimator=cfg.env.estimator or None)
        print(f"exported {member.key} -> {args.out} ({m.role}/{m.robot} v{m.version}, {len(m.actions)} actions, "
              f"weights sha256 {m.weights_sha256[:12]}…)")
    elif args.cmd == "verify":
        revoked = load_revocations(args.revoked) if args.revoked else frozenset()
        bundle = load_bundle(args.bundle, load_public_key(args.pubkey), revoked=revoked, robot=args.robot)
        m = bundle.manifest
        print(f"OK {args.bundle}: {m.role}/{m.robot} v{m.version} from {m.source.member}, signed by {bundle.key_id}")
    elif args.cmd == "info":
        manifest, signer, intact = inspect_bundle(args.bundle)
        print(json.dumps({"manifest": manifest.to_dict(), "signed_by": signer, "weights_intact": intact,
                          "signature_checked": False}, indent=2, sort_keys=True))
    elif args.cmd == "install":
        store = BundleStore(args.store, robot=args.robot)
        record = store.install(args.bundle, load_public_key(args.pubkey))
        print(f"installed {args.bundle} as {store.robot} v{record.version} in {args.store} "
              f"(key {record.key_id}, {record.bundle_file})")
    elif args.cmd == "revoke":
        store = BundleStore(args.store)
        added = revoke(store.revocations_path, args.key_id, args.reason)
        print(f"{'revoked' if added else 'already revoked'}: key {args.key_id} in {store.revocations_path}")
    else:
        from deploy.bundle_topic import push_bundle
        from deploy.zenoh_config import ZenohOptions

        data = Path(args.bundle).read_bytes()
        accepted, answer = push_bundle(ZenohOptions.from_args(args), args.robot, data, timeout_s=args.timeout)
        if not accepted:
            raise CliError(answer)
        print(answer)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit status (0 ok, 2 bad input or refused)."""
    return run(lambda: _main(_parser().parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())

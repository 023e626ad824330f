"""``python -m deploy.match --backend sim --seed S --json``: a whole penalty between two robot processes and
their runners over Zenoh on loopback, compared with the in-process episode of the same seed.

Processes (each its own Python, talking only over Zenoh on 127.0.0.1): the sim robot process
(:mod:`deploy.robot`, one session per robot identity), a runner per robot (:mod:`deploy.runner`, each
with its own bundle store), and this operator, which installs the bundles, arms both robots once their
runners listen, and reads the episode's JSON. ``--tls`` runs every session with mutual TLS and the access
control of ``deploy/zenoh/*.json5`` (certificates from :mod:`deploy.certs` in the work folder).

Bundles: ``--initiator B --responder B --pubkey P``, or ``--demo-policies`` (untrained random-weight
policies exported and signed with a fresh key in the work folder: the transport, not the play, is
what is tested). The printed line has ``outcome``, ``over_zenoh: true``, the match's and the reference's
results and ``agreement`` (same outcome, side, decisions, actions; crossing and contact-time differences
against the stated tolerance), and ``plain_env_agreement``: the same policies in the training env itself
(:func:`deploy.reference.plain_episode`), which differs by design (the robot side's mirror, clamps).

Calling loop (also what the tests drive, to kill a runner mid-episode)::

    with Match(work_dir, bundles, pubkey, seed=S, pace=1.0, tls=False) as m:
        m.start()                      # robot process + runners; bundles installed in their stores
        m.arm()                        # operator: arm both robots once their runners listen
        result = m.result(timeout_s)   # the robot process's JSON line
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from configs.loader import dump
from configs.schema import RunConfig
from deploy.cli import CliError, Parser, positive, run
from deploy.install import BundleStore
from deploy.keys import load_public_key
from deploy.manifest import BundleError
from deploy.verify import Bundle, load_bundle

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ("g1", "go2")
#: The match equals its in-process reference within these (when no tick answered late).
TOLERANCE = {"crossing_m": 1e-9, "time_s": 1e-9}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    """A child process with its output collected line by line (stdout and stderr)."""

    def __init__(self, name: str, args: list[str]) -> None:
        self.name = name
        env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.popen = subprocess.Popen([sys.executable, "-m", *args], cwd=REPO, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, bufsize=1)
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._read, args=(s, buf), daemon=True)
                         for s, buf in ((self.popen.stdout, self.out), (self.popen.stderr, self.err))]
        for t in self._threads:
            t.start()

    @staticmethod
    def _read(stream: Any, buf: list[str]) -> None:
        for line in stream:
            buf.append(line.rstrip("\n"))

    def wait_line(self, needle: str, timeout_s: float) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for line in list(self.out):
                if needle in line:
                    return line
            if self.popen.poll() is not None:
                time.sleep(0.2)
                break
            time.sleep(0.05)
        raise RuntimeError(f"{self.name} did not say {needle!r} within {timeout_s} s "
                           f"(exit {self.popen.poll()}; stderr: {' | '.join(self.err[-3:])})")

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout_s)
        for t in self._threads:
            t.join(2.0)


class Match:
    """The processes of one match (see the module docstring)."""

    def __init__(self, work: Path, bundles: dict[str, Path], pubkey: Path, *, seed: int, pace: float = 1.0,
                 tls: bool = False, answer_timeout_s: float = 0.5, zenoh_dir: Path | None = None) -> None:
        self.work, self.bundles, self.pubkey = Path(work), bundles, Path(pubkey)
        self.seed, self.pace, self.answer_timeout_s = seed, pace, answer_timeout_s
        self.tls = tls or zenoh_dir is not None
        self.zenoh_dir = zenoh_dir
        self.ports = {n: free_port() for n in ("robot-g1", "robot-go2", "runner-g1", "runner-go2")}
        self.procs: dict[str, Proc] = {}
        self.verified: dict[str, Bundle] = {}

    def __enter__(self) -> Match:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _scheme(self) -> str:
        return "tls" if self.tls else "tcp"

    def _endpoint(self, name: str, *, connect: bool = False) -> str:
        host = "localhost" if (connect and self.tls) else "127.0.0.1"
        return f"{self._scheme()}/{host}:{self.ports[name]}"

    def _zenoh_args(self, name: str) -> list[str]:
        return ["--zenoh-config", str(self.work / f"{name}.json5")] if self.tls else []

    def _prepare_tls(self) -> None:
        from deploy.certs import CertAuthority
        from deploy.zenoh_config import SHIPPED_DIR

        names = ("robot-g1", "robot-go2", "runner-g1", "runner-go2", "operator")
        if self.zenoh_dir is not None:              # the site's own configs and certificates
            for name in names:
                if not (self.zenoh_dir / f"{name}.json5").is_file():
                    raise CliError(f"--zenoh-dir {self.zenoh_dir} has no {name}.json5")
            shutil.copytree(self.zenoh_dir, self.work, dirs_exist_ok=True)
            return
        # deploy.match has no --force: what it can be told is a work folder without certificates in it
        hint = "the match makes fresh certificates: give it an empty or new --work-dir"
        ca = CertAuthority.create(self.work / "certs", hint=hint)
        for name in names:
            ca.issue(name, hint=hint)
            shutil.copy(SHIPPED_DIR / f"{name}.json5", self.work / f"{name}.json5")

    def start(self) -> None:
        self.work.mkdir(parents=True, exist_ok=True)
        pub = load_public_key(self.pubkey)
        envs = {}
        for robot in ROBOTS:
            store = BundleStore(self.work / f"store-{robot}", robot=robot)
            if store.installed() is None:
                store.install(self.bundles[robot], pub)
            self.verified[robot] = store.load_installed(pub)
            envs[robot] = self.verified[robot].manifest.env
        if envs["g1"] != envs["go2"]:
            raise BundleError("the two bundles were made for different env configs; a match needs one world")
        world_cfg = RunConfig(env=envs["go2"])
        check_layouts(self.verified, world_cfg)
        dump(world_cfg, self.work / "world.yaml")
        if self.tls:
            self._prepare_tls()
        world = ["deploy.robot", "--backend", "sim", "--robot", "g1", "--robot", "go2",
                 "--state-dir", str(self.work / "state"), "--config", str(self.work / "world.yaml"),
                 "--seed", str(self.seed), "--pace", str(self.pace), "--answer-timeout", str(self.answer_timeout_s),
                 "--json", "--listen", self._endpoint("robot-g1"), "--listen", self._endpoint("robot-go2"),
                 *self._zenoh_args("robot-g1"), *self._zenoh_args("robot-go2")]
        self.procs["robot"] = Proc("robot process", world)
        for robot in ROBOTS:
            self.procs[f"runner-{robot}"] = Proc(f"runner {robot}", [
                "deploy.runner", "--robot", robot, "--pubkey", str(self.pubkey), "--store",
                str(self.work / f"store-{robot}"), "--state-dir", str(self.work / f"runner-state-{robot}"),
                "--listen", self._endpoint(f"runner-{robot}"),
                "--connect", self._endpoint(f"robot-{robot}", connect=True), *self._zenoh_args(f"runner-{robot}")])
        for robot in ROBOTS:
            self.procs[f"runner-{robot}"].wait_line("ready", 120.0)

    def operator(self) -> Any:
        """A Zenoh bridge with the operator's identity, connected to both robots and both runners."""
        from deploy.bridge import ZenohBridge
        from deploy.zenoh_config import ZenohOptions, build_config

        connect = tuple(self._endpoint(n, connect=True) for n in self.ports)
        cfg = self.work / "operator.json5" if self.tls else None
        return ZenohBridge(build_config(ZenohOptions(config_file=cfg, listen=(f"{self._scheme()}/127.0.0.1:{free_port()}",),
                                                     connect=connect)))

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm both robots (the robot process starts the episode once both are armed)."""
        from deploy.messages import Channel

        with self.operator() as op:
            for robot in ROBOTS:
                if not op.wait_for_subscriber(robot, Channel.ARM, timeout_s):
                    raise RuntimeError(f"the robot process does not listen for {robot}'s arm")
                op.send(robot, Channel.ARM, [1.0])
            time.sleep(0.3)

    def result(self, timeout_s: float) -> dict[str, Any]:
        """The robot process's episode result (its JSON line)."""
        line = self.procs["robot"].wait_line('"outcome"', timeout_s)
        return json.loads(line)

    def stop(self) -> None:
        for name in ("runner-g1", "runner-go2", "robot"):
            if name in self.procs:
                self.procs[name].stop()


def check_layouts(verified: dict[str, Bundle], cfg: RunConfig) -> None:
    """Refuse bundles whose observation frames are not the ones this world sends (every frame would be
    refused as ``wrong_dim`` and every decision answered late). The robot side does not run the frozen intent
    estimator (:class:`deploy.sim.SimWorld` builds its env without one), so its keeper frames carry no ŷ
    whatever ``env.estimator`` says: a keeper trained with ŷ needs a bundle that carries its estimator (the
    runner appends ŷ), and one without is refused by name."""
    from league.run import policy_specs

    specs = policy_specs(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, estimator="")))
    k = cfg.env.pitch.num_regions
    for robot, role in (("g1", "initiator"), ("go2", "responder")):
        manifest = verified[robot].manifest
        obs, want = manifest.obs, specs[role].obs_shape
        # the width the robot sends: a bundle's estimator adds ŷ in the runner
        sent = obs.frame_dim - (manifest.estimator.num_sides if manifest.estimator is not None else 0)
        if role == "responder" and manifest.estimator is None and (obs.history_len, sent) == (want[0], want[1] + k):
            raise BundleError(f"{robot}'s bundle reads the intent estimator's ŷ ({obs.history_len}x{obs.frame_dim}) "
                              f"but carries no estimator, so this world sends {want[0]}x{want[1]}: export it with "
                              f"its run's estimator")
        if (obs.history_len, sent) != want:
            raise BundleError(f"{robot}'s bundle reads {obs.history_len}x{sent} observation histories; "
                              f"this world sends {want[0]}x{want[1]} (re-export it from a pool trained on this env)")


def _num(v: Any) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _close(a: Any, b: Any, tol: float) -> bool:
    a, b = _num(a), _num(b)
    if a is None or b is None:
        return a is None and b is None
    return bool(abs(a - b) <= tol)


def agreement(match: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    """How the match over Zenoh compares with its in-process reference."""
    diffs = {k: (None if _num(match.get(k)) is None or _num(ref.get(k)) is None
                 else abs(float(match[k]) - float(ref[k]))) for k in ("crossing_y", "crossing_z", "t_contact", "t_cross", "t_block", "ball_speed")}
    late = sum(b["late"] for b in match["bodies"].values()) + match["late_decisions"]
    same = {"outcome": match["outcome"] == ref["outcome"], "side": match["side"] == ref["side"],
            "decisions": match["decisions"] == ref["decisions"], "sim_steps": match["sim_steps"] == ref["sim_steps"],
            "actions": match["actions"] == ref["actions"]}
    within = all(_close(match.get(k), ref.get(k), TOLERANCE["crossing_m"]) for k in ("crossing_y", "crossing_z")) \
        and all(_close(match.get(k), ref.get(k), TOLERANCE["time_s"]) for k in ("t_contact", "t_cross", "t_block"))
    return {"same": same, "abs_diff": diffs, "tolerance": TOLERANCE, "late_answers": late,
            "within_tolerance": bool(within and all(same.values()))}


def agreement_summary(match: dict[str, Any], plain: dict[str, Any]) -> dict[str, Any]:
    """How the deployed chain compares with the training env itself (different by design: mirror, clamps)."""
    dy = None if _num(match.get("crossing_y")) is None or _num(plain.get("crossing_y")) is None \
        else abs(float(match["crossing_y"]) - float(plain["crossing_y"]))
    return {"same_outcome": match["outcome"] == plain["outcome"], "same_side": match["side"] == plain["side"],
            "crossing_y_abs_diff": dy, "same_actions": match["actions"] == plain["actions"]}


def demo_bundles(work: Path, seed: int) -> tuple[dict[str, Path], Path]:
    """Untrained random-weight policies for both roles in the default env, exported and signed here."""
    from deploy.export import export_bundle, read_pool_member
    from deploy.keys import generate_keypair, load_private_key
    from league.pool import LocalPolicyPool
    from league.run import policy_specs

    cfg = RunConfig()
    env = cfg.env
    pool = LocalPolicyPool(work / "pool")
    rng = np.random.default_rng(seed)
    specs = policy_specs(cfg)          # the env's own frame layout (a stale width is refused as wrong_dim)
    pair = generate_keypair(work / "keys", passphrase=None)
    out: dict[str, Path] = {}
    for robot, role in (("g1", "initiator"), ("go2", "responder")):
        (h, frame), n_act = specs[role].obs_shape, specs[role].n_actions
        dims = [h * frame, 32, n_act]
        tensors = {}
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            tensors[f"actor.{2 * i}.weight"] = rng.normal(0, 1.0 / math.sqrt(a), (b, a)).astype(np.float32)
            tensors[f"actor.{2 * i}.bias"] = np.zeros(b, np.float32)
        info = pool.add(role, tensors, parent_id=None, learner_iteration=0, weights_version=0,
                        obs_shape=(h, frame), action_shape=())
        out[robot] = work / f"{robot}.tar"
        export_bundle(read_pool_member(work / "pool" / info.key), load_private_key(pair.private), out[robot],
                      env=env, version=1)
    return out, pair.public


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.match", description="A whole penalty over Zenoh between robot processes and runners.")
    p.add_argument("--backend", required=True, choices=("sim",))
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--initiator", help="the G1's bundle")
    p.add_argument("--responder", help="the Go2's bundle")
    p.add_argument("--pubkey", help="public key of the bundles' signer")
    p.add_argument("--demo-policies", action="store_true", help="untrained random policies signed with a fresh key")
    p.add_argument("--pace", type=float, default=0.0, help="wall s per sim s (default 0: lockstep; 1: real time)")
    p.add_argument("--tls", action="store_true", help="mutual TLS and access control on every session (the "
                   "shipped deploy/zenoh configs, fresh certificates in the work folder)")
    p.add_argument("--zenoh-dir", help="a folder with robot-*/runner-*/operator .json5 configs and their certs/ "
                   "(implies --tls; endpoints are set per run on free loopback ports)")
    p.add_argument("--work-dir", help="keep stores, certificates and configs here (default: a temp folder)")
    p.add_argument("--timeout", type=positive(), default=300.0, help="seconds for the whole match (default 300)")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    return p


def _main(args: argparse.Namespace) -> int:
    if not math.isfinite(args.pace) or args.pace < 0:
        raise CliError(f"--pace must be >= 0, got {args.pace}")
    work = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="penalty-match-"))
    if args.work_dir and work.exists() and any(work.iterdir()):
        raise CliError(f"work folder {work} is not empty (refusing to reuse what is there)")
    if args.demo_policies:
        bundles, pubkey = demo_bundles(work, args.seed)
    elif args.initiator and args.responder and args.pubkey:
        bundles, pubkey = {"g1": Path(args.initiator), "go2": Path(args.responder)}, Path(args.pubkey)
        for robot, path in bundles.items():
            load_bundle(path, load_public_key(pubkey), robot=robot)
    else:
        raise CliError("give --initiator, --responder and --pubkey, or --demo-policies")
    t0 = time.monotonic()
    zenoh_dir = Path(args.zenoh_dir) if args.zenoh_dir else None
    with Match(work, bundles, pubkey, seed=args.seed, pace=args.pace, tls=args.tls, zenoh_dir=zenoh_dir) as m:
        try:
            m.start()
            m.arm()
            result = m.result(args.timeout)
        except RuntimeError as exc:
            raise CliError(str(exc)) from None
        wall = time.monotonic() - t0
        from deploy.reference import plain_episode, reference_episode

        env = m.verified["go2"].manifest.env
        ref = reference_episode(m.verified, env, args.seed)
        plain = plain_episode(m.verified, env, args.seed)
    keys = ("outcome", "side", "crossing_y", "crossing_z", "t_contact", "decisions", "sim_steps")
    out = {"outcome": result["outcome"], "side": result["side"], "over_zenoh": True, "seed": args.seed,
           "tls": m.tls, "pace": args.pace, "policies": "random-untrained" if args.demo_policies else "bundles",
           "match": result, "reference": ref, "agreement": agreement(result, ref),
           "plain_env": {k: plain[k] for k in keys}, "plain_env_agreement": agreement_summary(result, plain),
           "wall_s": round(wall, 2)}
    text = json.dumps(out, allow_nan=True).replace("NaN", "null")
    print(text if args.json else f"outcome {out['outcome']} side {out['side']} over Zenoh; "
          f"agreement with the in-process episode: {out['agreement']['within_tolerance']}")
    if not args.work_dir:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(lambda: _main(_parser().parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())

"""The base intent estimator f_ω: an MLP classifier of the initiator's final side Y ∈ {0..K−1} from the
responder's observation history (paper Sec. III-A: ŷ_t = f_ω(h_t^G), frozen during self-play), and, when the
data carries the ball's goal-plane crossing points, a second MLP predicting that lateral crossing point (m).

Training (:func:`train_estimator`) is plain supervised cross-entropy with Adam on (history, final side)
pairs, after fitting an observation normaliser on the training split; the lateral head is then fitted by
least squares on the same split with its own initialisation and minibatch order, so the side classifier is
the same with or without it. Only the side distribution ŷ enters the responder's observation; the lateral
prediction is measured (the Policy-F state recording's prediction error). The validation split is drawn by
``groups`` (episode ids) when given, so histories of one episode never straddle the split; the model keeps
its train and validation accuracy (and the lateral head's mean absolute errors).

On disk (:meth:`EstimatorModel.save` / :meth:`EstimatorModel.load`) an estimator is a directory with
``estimator.safetensors`` (network and normaliser tensors, sha256 in its metadata) and ``estimator.json``
(obs shape, K, hidden sizes, accuracies, the tensor hash, and under ``data`` where the training data came
from: :func:`data_provenance`). Missing or corrupt files raise :class:`EstimatorLoadError`.

CLI (the game layer supplies the data collection, so the library part of this module imports no simulator)::

    python -m learners.estimator --config FILE --out DIR [--data DATA.npz] [--save-data DATA.npz] [key=value ...]

``DATA.npz`` holds ``histories`` [N, H, D], ``labels`` [N] and optionally ``groups`` [N] and ``crossings`` [N]. Without ``--data``
the ``__main__`` entry wires in :func:`actors.estimator_data.collect_estimator_data` (imported lazily there,
only when run as a program), which runs ``learner.estimator_episodes`` nominal rollouts; ``--save-data``
keeps what was collected. An ``--out`` that already holds an estimator, or a ``--save-data`` file that exists,
is refused (one line, exit 2) before any data is collected: a run names its frozen estimator by directory.
Other entry points call :func:`main` with their own ``collect=``.
"""

from __future__ import annotations

import io
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
import torch
from torch import nn

from common.cli import OneLineParser, run_cli
from configs import loader
from configs.schema import LearnerConfig, RunConfig
from learners.core import Estimator
from learners.io import atomic_write, content_hash
from learners.model import mlp
from learners.normalizer import RunningNormalizer

WEIGHTS_FILE = "estimator.safetensors"
META_FILE = "estimator.json"
FORMAT = "penalty-league/estimator/1"


class EstimatorLoadError(ValueError):
    """An estimator directory is missing files, or its files are unreadable, corrupt or inconsistent."""


@dataclass(frozen=True)
class EstimatorData:
    """Supervised data: ``histories`` float [N, H, D], ``labels`` int [N] in [0, K), ``groups`` int [N] or None,
    ``crossings`` float [N] (the ball's lateral goal-plane crossing point of the history's episode, m; NaN
    where unknown) or None."""

    histories: np.ndarray
    labels: np.ndarray
    groups: np.ndarray | None = None
    crossings: np.ndarray | None = None

    def __post_init__(self) -> None:
        h = np.asarray(self.histories, dtype=np.float32)
        y = np.asarray(self.labels)
        if h.ndim != 3 or len(h) == 0:
            raise ValueError(f"estimator histories must be a non-empty [N, H, D] array, got shape {h.shape}")
        if y.shape != (len(h),) or not np.issubdtype(y.dtype, np.integer):
            raise ValueError(f"estimator labels must be integers of shape ({len(h)},), got {y.dtype} {y.shape}")
        object.__setattr__(self, "histories", h)
        object.__setattr__(self, "labels", y.astype(np.int64))
        if self.groups is not None:
            g = np.asarray(self.groups)
            if g.shape != (len(h),):
                raise ValueError(f"estimator groups must have shape ({len(h)},), got {g.shape}")
            object.__setattr__(self, "groups", g)
        if self.crossings is not None:
            c = np.asarray(self.crossings, dtype=np.float64)
            if c.shape != (len(h),):
                raise ValueError(f"estimator crossings must have shape ({len(h)},), got {c.shape}")
            object.__setattr__(self, "crossings", c)


@dataclass(frozen=True)
class EstimatorReport:
    """What training measured (stored in ``estimator.json``)."""

    train_accuracy: float
    val_accuracy: float
    num_train: int
    num_val: int
    epochs: int
    lateral_train_mae: float | None = None     # the lateral head's mean |predicted − realized crossing| (m)
    lateral_val_mae: float | None = None


class EstimatorModel(Estimator):
    """f_ω: normaliser → tanh MLP → softmax over the K sides (and, with ``lateral``, a tanh MLP → the ball's
    lateral crossing point in metres)."""

    def __init__(self, obs_shape: tuple[int, int], num_sides: int, hidden: tuple[int, ...], seed: int = 0,
                 report: EstimatorReport | None = None, lateral: bool = False) -> None:
        self.obs_shape = (int(obs_shape[0]), int(obs_shape[1]))
        if min(self.obs_shape) < 1 or num_sides < 2 or not hidden or min(hidden) < 1:
            raise ValueError(f"invalid estimator shape: obs {obs_shape}, K {num_sides}, hidden {hidden}")
        self._num_sides = int(num_sides)
        self.hidden = tuple(int(h) for h in hidden)
        self.net = mlp(self.obs_shape[0] * self.obs_shape[1], self.hidden, self._num_sides, 1.0,
                       torch.Generator().manual_seed(int(seed)))
        self.normalizer = RunningNormalizer((self.obs_shape[1],))
        self.report = report
        self.lateral_net = None if not lateral else mlp(
            self.obs_shape[0] * self.obs_shape[1], self.hidden, 1, 1.0, torch.Generator().manual_seed(int(seed) + 2))

    @property
    def num_sides(self) -> int:
        return self._num_sides

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits [B, K] for *normalised* histories [B, H, D] (training path)."""
        return self.net(obs.flatten(1))

    def _prepare(self, obs_history: np.ndarray) -> torch.Tensor:
        obs = np.asarray(obs_history, dtype=np.float32)
        if obs.ndim != 3 or obs.shape[1:] != self.obs_shape:
            raise ValueError(f"estimator expects histories [B, {self.obs_shape[0]}, {self.obs_shape[1]}], "
                             f"got {obs.shape}")
        return torch.from_numpy(self.normalizer.normalize(obs))

    def predict(self, obs_history: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return torch.softmax(self.logits(self._prepare(obs_history)), dim=-1).numpy()

    @property
    def has_lateral(self) -> bool:
        return self.lateral_net is not None

    def predict_lateral(self, obs_history: np.ndarray) -> np.ndarray:
        """Predicted lateral crossing points [B] (m) of histories [B, H, D]; ValueError without the head."""
        if self.lateral_net is None:
            raise ValueError("this estimator has no lateral head (retrain it on data with crossing points)")
        with torch.inference_mode():
            return self.lateral_net(self._prepare(obs_history).flatten(1))[:, 0].numpy().astype(np.float64)

    def accuracy(self, histories: np.ndarray, labels: np.ndarray) -> float:
        """Fraction of histories whose most probable side equals the label."""
        return float((self.predict(histories).argmax(axis=1) == np.asarray(labels)).mean())

    # ------------------------------------------------------------------------------------------- files
    def tensors(self) -> dict[str, np.ndarray]:
        out = {f"net.{k}": v.detach().cpu().numpy().copy() for k, v in self.net.state_dict().items()}
        out.update({f"obs_norm.{k}": v for k, v in self.normalizer.state_dict().items()})
        if self.lateral_net is not None:
            out.update({f"lateral.{k}": v.detach().cpu().numpy().copy() for k, v in self.lateral_net.state_dict().items()})
        return out

    def save(self, directory: str | Path, data: dict[str, Any] | None = None) -> Path:
        """Write ``estimator.safetensors`` and ``estimator.json`` into ``directory`` (created if needed).

        ``data`` says where the training data came from (:func:`data_provenance`); it is kept in
        ``estimator.json`` under ``data`` so that a run can check its config trained this estimator."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        tensors = self.tensors()
        digest = content_hash(tensors)
        meta = {
            "format": FORMAT, "obs_shape": list(self.obs_shape), "num_sides": self.num_sides,
            "hidden": list(self.hidden), "sha256": digest, "lateral": self.has_lateral,
            "report": None if self.report is None else asdict(self.report), "data": data,
        }
        atomic_write(out / WEIGHTS_FILE, safetensors.numpy.save(tensors, metadata={"format": FORMAT, "sha256": digest}))
        atomic_write(out / META_FILE, (json.dumps(meta, indent=2) + "\n").encode())
        return out

    @classmethod
    def load(cls, directory: str | Path) -> EstimatorModel:
        """Rebuild a saved estimator; raise :class:`EstimatorLoadError` on any problem."""
        d = Path(directory)
        meta_path, weights_path = d / META_FILE, d / WEIGHTS_FILE
        for p in (meta_path, weights_path):
            if not p.is_file():
                raise EstimatorLoadError(f"{p}: file not found (is {d} an estimator directory?)")
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("format") != FORMAT:
                raise ValueError(f"format is {meta.get('format')!r}, expected {FORMAT!r}")
            report = None if meta.get("report") is None else EstimatorReport(**meta["report"])
            model = cls(tuple(meta["obs_shape"]), int(meta["num_sides"]), tuple(meta["hidden"]), report=report,
                        lateral=bool(meta.get("lateral", False)))
        except (ValueError, KeyError, TypeError) as err:
            raise EstimatorLoadError(f"{meta_path}: invalid estimator metadata ({type(err).__name__}: {err})") from None
        try:
            tensors = safetensors.numpy.load(weights_path.read_bytes())
        except Exception as err:  # SafetensorError and friends: the file is not a valid safetensors file
            raise EstimatorLoadError(f"{weights_path}: not a readable safetensors file ({err})") from None
        if content_hash(tensors) != meta.get("sha256"):
            raise EstimatorLoadError(f"{weights_path}: content hash does not match {META_FILE} (corrupt or mixed files)")
        try:
            model.net.load_state_dict({k[4:]: torch.from_numpy(v.copy()) for k, v in tensors.items()
                                       if k.startswith("net.")}, strict=True)
            model.normalizer.load_state_dict({k: tensors[f"obs_norm.{k}"] for k in ("mean", "var", "count")})
            if model.lateral_net is not None:
                model.lateral_net.load_state_dict({k[8:]: torch.from_numpy(v.copy()) for k, v in tensors.items()
                                                   if k.startswith("lateral.")}, strict=True)
                model.lateral_net.eval()
        except (RuntimeError, KeyError, ValueError) as err:
            raise EstimatorLoadError(f"{weights_path}: tensors do not fit {META_FILE}: {err}") from None
        model.net.eval()
        return model


def split_indices(n: int, val_fraction: float, rng: np.random.Generator,
                  groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) index arrays; whole groups go to one side when ``groups`` is given. Both non-empty."""
    if groups is None:
        groups = np.arange(n)
    unique = np.unique(groups)
    if len(unique) < 2:
        raise ValueError(f"need at least 2 samples/groups to split train and validation, got {len(unique)}")
    num_val = min(max(1, round(val_fraction * len(unique))), len(unique) - 1)
    val_groups = rng.permutation(unique)[:num_val]
    is_val = np.isin(groups, val_groups)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def train_estimator(histories: np.ndarray, labels: np.ndarray, cfg: LearnerConfig, *, num_sides: int,
                    seed: int = 0, groups: np.ndarray | None = None,
                    crossings: np.ndarray | None = None) -> EstimatorModel:
    """Fit f_ω on (history, final side) pairs with the ``cfg.estimator_*`` settings; deterministic in ``seed``.

    Args:
        histories: float [N, H, D] responder observation histories (without ŷ).
        labels: int [N], the realised final side Y of each history's episode, in [0, num_sides).
        cfg: the learner config (``estimator_hidden/epochs/lr/batch_size/val_fraction``).
        num_sides: K.
        seed: seeds the split, the init and the minibatch order.
        groups: optional episode id per history; the validation split then holds out whole episodes.
        crossings: optional lateral crossing point per history (m, NaN unknown): fits the lateral head on
            the training histories whose crossing is known (needs at least two).
    """
    data = EstimatorData(histories, labels, groups, crossings)
    if data.labels.min() < 0 or data.labels.max() >= num_sides:
        raise ValueError(f"estimator labels must be in [0, {num_sides}), got range "
                         f"[{data.labels.min()}, {data.labels.max()}]")
    rng = np.random.default_rng(seed)
    train_idx, val_idx = split_indices(len(data.labels), cfg.estimator_val_fraction, rng, data.groups)
    lateral = data.crossings is not None and int(np.isfinite(data.crossings[train_idx]).sum()) >= 2
    model = EstimatorModel(data.histories.shape[1:], num_sides, cfg.estimator_hidden, seed=seed, lateral=lateral)
    model.normalizer.update(data.histories[train_idx])
    x = torch.from_numpy(model.normalizer.normalize(data.histories[train_idx]))
    y = torch.from_numpy(data.labels[train_idx])
    optimizer = torch.optim.Adam(model.net.parameters(), lr=cfg.estimator_lr)
    gen = torch.Generator().manual_seed(seed + 1)
    loss_fn = nn.CrossEntropyLoss()
    model.net.train()
    for _ in range(cfg.estimator_epochs):
        perm = torch.randperm(len(y), generator=gen)
        for idx in perm.split(cfg.estimator_batch_size):
            loss = loss_fn(model.logits(x[idx]), y[idx])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    model.net.eval()
    maes: tuple[float | None, float | None] = (None, None)
    if lateral:
        assert data.crossings is not None
        maes = _fit_lateral(model, data, train_idx, val_idx, cfg, seed)
    model.report = EstimatorReport(
        train_accuracy=model.accuracy(data.histories[train_idx], data.labels[train_idx]),
        val_accuracy=model.accuracy(data.histories[val_idx], data.labels[val_idx]),
        num_train=int(len(train_idx)), num_val=int(len(val_idx)), epochs=cfg.estimator_epochs,
        lateral_train_mae=maes[0], lateral_val_mae=maes[1],
    )
    return model


def _fit_lateral(model: EstimatorModel, data: EstimatorData, train_idx: np.ndarray, val_idx: np.ndarray,
                 cfg: LearnerConfig, seed: int) -> tuple[float | None, float | None]:
    """Least-squares fit of the lateral head on the training histories with a known crossing (the side
    classifier's normaliser, its own minibatch order); (train, val) mean absolute errors in metres."""
    assert model.lateral_net is not None and data.crossings is not None
    net = model.lateral_net
    known = train_idx[np.isfinite(data.crossings[train_idx])]
    x = torch.from_numpy(model.normalizer.normalize(data.histories[known])).flatten(1)
    target = torch.from_numpy(data.crossings[known].astype(np.float32))
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.estimator_lr)
    gen = torch.Generator().manual_seed(seed + 3)
    net.train()
    for _ in range(cfg.estimator_epochs):
        for idx in torch.randperm(len(target), generator=gen).split(cfg.estimator_batch_size):
            loss = torch.mean((net(x[idx])[:, 0] - target[idx]) ** 2)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    net.eval()

    def mae(idx: np.ndarray) -> float | None:
        idx = idx[np.isfinite(data.crossings[idx])]
        if not len(idx):
            return None
        return float(np.mean(np.abs(model.predict_lateral(data.histories[idx]) - data.crossings[idx])))

    return mae(train_idx), mae(val_idx)


def load_data(path: str | Path) -> EstimatorData:
    """Read ``histories``, ``labels`` and optional ``groups`` and ``crossings`` from an ``.npz`` (no pickle)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return EstimatorData(f["histories"], f["labels"], f["groups"] if "groups" in f.files else None,
                                 f["crossings"] if "crossings" in f.files else None)
    except (OSError, KeyError, ValueError) as err:
        raise ValueError(f"{path}: cannot read estimator data ({err})") from None


def save_data(path: str | Path, data: EstimatorData) -> Path:
    """Write ``data`` as an ``.npz`` that :func:`load_data` reads back (atomically; no pickle)."""
    arrays = {"histories": data.histories, "labels": data.labels}
    if data.groups is not None:
        arrays["groups"] = data.groups
    if data.crossings is not None:
        arrays["crossings"] = data.crossings
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    out = Path(path)
    atomic_write(out, buf.getvalue())
    return out


Collect = Callable[[RunConfig, int], EstimatorData]


def data_provenance(cfg: LearnerConfig, data_file: str | None = None) -> dict[str, Any]:
    """What ``estimator.json`` records of the training data: ``source: collection`` with the config's
    collection settings, or ``source: file`` with the ``--data`` file it was read from (whose collection this
    module cannot know). Other trainers record their own ``source`` (the reproduction's DAgger rounds)."""
    if data_file is not None:
        return {"source": "file", "file": str(data_file)}
    return {"source": "collection", "samples": cfg.estimator_samples,
            "revision_prob": cfg.estimator_revision_prob, "episodes": cfg.estimator_episodes}


def _check_outputs(out: Path, save_data: str | None) -> str | None:
    """Why ``--out`` / ``--save-data`` cannot be written without replacing something, or None. Checked before
    any data is read or collected: a retrain must not silently replace the frozen estimator a run names."""
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a directory"
    for name in (META_FILE, WEIGHTS_FILE):
        if (out / name).exists():
            return f"{out / name} exists; pass another --out or move the estimator in {out} aside"
    if save_data is not None and Path(save_data).exists():
        return f"--save-data {save_data} exists; pass another path or move it aside"
    return None


def main(argv: Sequence[str] | None = None, collect: Collect | None = None) -> int:
    """Train and save a base estimator; print a one-line JSON summary. Returns the exit code.

    ``collect(run_config, seed)`` supplies the data (nominal rollouts, from the game layer); ``--data``
    reads an ``.npz`` instead. Config errors exit 2 with one line, as everywhere; so does an ``--out`` that
    already holds an estimator or a ``--save-data`` file that exists (refused before any data is collected,
    nothing written).
    """
    parser = OneLineParser(prog="python -m learners.estimator",
                                     description="Train the base intent estimator f_ω and save it to a directory.")
    parser.add_argument("--config", required=True, help="run config YAML (learner.estimator_* and env.pitch used)")
    parser.add_argument("--out", required=True, help="output directory for estimator.safetensors/.json")
    parser.add_argument("--data", help="npz with histories/labels[/groups]; default: collect from the env")
    parser.add_argument("--save-data", help="also write the collected (or read) data to this npz")
    parser.add_argument("overrides", nargs="*", help="dotted key=value config overrides")
    args = parser.parse_args(argv)
    with loader.exit_on_config_error():
        cfg = loader.load(RunConfig, args.config, args.overrides)
    problem = _check_outputs(Path(args.out), args.save_data)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.data is not None:
        try:
            data = load_data(args.data)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    elif collect is not None:
        try:
            data = collect(cfg, cfg.seed)
        except ValueError as err:
            print(f"error: estimator data collection failed: {err}", file=sys.stderr)
            return 1
    else:
        print("error: no --data given and no data collector wired into this entry point", file=sys.stderr)
        return 2
    if args.save_data is not None:
        save_data(args.save_data, data)
    model = train_estimator(data.histories, data.labels, cfg.learner, num_sides=cfg.env.pitch.num_regions,
                            seed=cfg.seed, groups=data.groups, crossings=data.crossings)
    out = model.save(args.out, data=data_provenance(cfg.learner, args.data))
    print(json.dumps({"out": str(out), **(asdict(model.report) if model.report else {})}))
    return 0


__all__ = [
    "Collect", "EstimatorData", "EstimatorLoadError", "EstimatorModel", "EstimatorReport", "data_provenance",
    "load_data", "main",
    "save_data", "split_indices", "train_estimator",
]

if __name__ == "__main__":
    # The program wires the game layer in; importing learners.estimator as a library never loads MuJoCo.
    from actors.estimator_data import collect_estimator_data

    raise SystemExit(run_cli("python -m learners.estimator", lambda: main(collect=collect_estimator_data)))

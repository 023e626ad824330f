"""The check that a bundle's tensors fit its manifest (shared by export, verification and the runtime)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from deploy.manifest import EST_NORM_MEAN, EST_NORM_VAR, NORM_MEAN, NORM_VAR, BundleError, Manifest


def check_tensors(manifest: Manifest, tensors: Mapping[str, np.ndarray]) -> None:
    """``BundleError`` unless every layer's weight/bias is present, float32, finite and the layers chain from
    the observation size to one logit per action; the optional normaliser must have a frame-sized shape."""
    dim = manifest.obs.flat_dim
    for i, lay in enumerate(manifest.network.layers):
        if lay.weight not in tensors:
            raise BundleError(f"bundle weights lack layer {i} tensor {lay.weight!r}")
        w = tensors[lay.weight]
        if w.dtype != np.float32 or w.ndim != 2 or w.shape[1] != dim:
            raise BundleError(f"bundle tensor {lay.weight!r} must be float32 [out, {dim}], got {w.dtype} {w.shape}")
        if lay.bias is not None:
            if lay.bias not in tensors:
                raise BundleError(f"bundle weights lack layer {i} tensor {lay.bias!r}")
            b = tensors[lay.bias]
            if b.dtype != np.float32 or b.shape != (w.shape[0],):
                raise BundleError(f"bundle tensor {lay.bias!r} must be float32 [{w.shape[0]}], got {b.dtype} {b.shape}")
        if i < len(manifest.network.hidden) and w.shape[0] != manifest.network.hidden[i]:
            raise BundleError(f"bundle layer {i} has {w.shape[0]} outputs, manifest hidden says "
                              f"{manifest.network.hidden[i]}")
        dim = w.shape[0]
    if dim != len(manifest.actions):
        raise BundleError(f"bundle network gives {dim} logits for {len(manifest.actions)} actions")
    has_mean, has_var = NORM_MEAN in tensors, NORM_VAR in tensors
    if has_mean != has_var:
        raise BundleError(f"bundle weights carry only one of {NORM_MEAN!r} and {NORM_VAR!r}")
    if has_mean:
        obs = manifest.obs
        ok = {(obs.frame_dim,), (obs.history_len, obs.frame_dim), (obs.flat_dim,)}
        for name in (NORM_MEAN, NORM_VAR):
            t = tensors[name]
            if t.dtype != np.float32 or t.shape not in ok:
                raise BundleError(f"bundle tensor {name!r} must be float32 of shape [frame_dim], "
                                  f"[history_len, frame_dim] or [history_len*frame_dim], got {t.dtype} {t.shape}")
        if np.any(tensors[NORM_VAR] < 0):
            raise BundleError(f"bundle tensor {NORM_VAR!r} has negative variances")
    est = manifest.estimator
    if est is not None:
        dim = est.history_len * est.frame_dim
        for i, lay in enumerate(est.layers):
            w = tensors.get(lay.weight)
            if w is None or w.dtype != np.float32 or w.ndim != 2 or w.shape[1] != dim:
                raise BundleError(f"bundle estimator layer {i} tensor {lay.weight!r} must be float32 [out, {dim}]")
            if lay.bias is not None:
                b = tensors.get(lay.bias)
                if b is None or b.dtype != np.float32 or b.shape != (w.shape[0],):
                    raise BundleError(f"bundle estimator layer {i} tensor {lay.bias!r} must be float32 [{w.shape[0]}]")
            dim = w.shape[0]
        if dim != est.num_sides:
            raise BundleError(f"bundle estimator gives {dim} logits for {est.num_sides} sides")
        if (EST_NORM_MEAN in tensors) != (EST_NORM_VAR in tensors):
            raise BundleError(f"bundle weights carry only one of {EST_NORM_MEAN!r} and {EST_NORM_VAR!r}")
        for name in (EST_NORM_MEAN, EST_NORM_VAR):
            if name in tensors and (tensors[name].dtype != np.float32 or tensors[name].shape != (est.frame_dim,)):
                raise BundleError(f"bundle tensor {name!r} must be float32 [{est.frame_dim}]")
        if EST_NORM_VAR in tensors and np.any(tensors[EST_NORM_VAR] < 0):
            raise BundleError(f"bundle tensor {EST_NORM_VAR!r} has negative variances")
    for name, t in tensors.items():
        if not np.all(np.isfinite(t)):
            raise BundleError(f"bundle tensor {name!r} has non-finite values")


__all__ = ["check_tensors"]

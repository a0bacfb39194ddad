"""Rigid transforms between paired 3D point sets (Kabsch / Horn's method)."""

from __future__ import annotations

import numpy as np


def rigid_fit(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3), no reflection, and translation t (3,) minimizing
    sum |R source_k + t - target_k|^2 over paired finite points (k, 3), k >= 3
    not all on a line (for a unique R); units of the inputs."""
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"paired (k, 3) points expected; got {source.shape} and {target.shape}")
    if source.shape[0] < 3:
        raise ValueError(f"{source.shape[0]} points; a rigid fit needs at least 3")
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, ct - rotation @ cs

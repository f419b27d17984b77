"""Per-episode and dataset statistics in LeRobot's shape (min, max, mean, std, count, quantiles)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
STAT_NAMES = ("min", "max", "mean", "std", "count", *QUANTILES)

Stats = dict[str, npt.NDArray[np.float64]]


def array_stats(values: npt.NDArray[Any]) -> Stats:
    """Stats over axis 0 (one per dimension) of an episode's column."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out: Stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([x.shape[0]], dtype=np.float64),
    }
    for name, q in QUANTILES.items():
        out[name] = np.quantile(x, q, axis=0)
    return out


class ChannelHistogram:
    """Per-channel histogram of uint8 RGB values on a pixel subsample: exact stats, O(1) memory."""

    def __init__(self, stride: int = 8) -> None:
        self.stride = stride
        self.counts = np.zeros((3, 256), dtype=np.int64)
        self.frames = 0

    def add(self, rgb: npt.NDArray[np.uint8]) -> None:
        sample = rgb[:: self.stride, :: self.stride].reshape(-1, 3)
        for c in range(3):
            self.counts[c] += np.bincount(sample[:, c], minlength=256)
        self.frames += 1

    def stats(self) -> Stats:
        """Per-channel stats of RGB scaled to [0, 1], shape (3, 1, 1) like LeRobot's images."""
        levels = np.arange(256, dtype=np.float64) / 255.0
        total = self.counts.sum(axis=1).astype(np.float64)
        total[total == 0] = 1.0
        mean = (self.counts * levels).sum(axis=1) / total
        var = (self.counts * (levels[None, :] - mean[:, None]) ** 2).sum(axis=1) / total
        cdf = np.cumsum(self.counts, axis=1) / total[:, None]
        nonzero = self.counts > 0
        out: Stats = {
            "min": np.array([levels[np.argmax(nz)] if nz.any() else 0.0 for nz in nonzero]),
            "max": np.array(
                [levels[255 - np.argmax(nz[::-1])] if nz.any() else 0.0 for nz in nonzero]
            ),
            "mean": mean,
            "std": np.sqrt(var),
        }
        for name, q in QUANTILES.items():
            out[name] = np.array([levels[min(255, int(np.searchsorted(c, q)))] for c in cdf])
        shaped = {k: v.reshape(3, 1, 1) for k, v in out.items()}
        shaped["count"] = np.array([self.frames], dtype=np.float64)
        return shaped


def aggregate(per_episode: list[Stats]) -> Stats:
    """Dataset stats from episode stats: exact min/max/mean/std, count-weighted quantiles."""
    counts = np.array([float(s["count"][0]) for s in per_episode])
    total = counts.sum()
    w = counts / total

    def weighted(key: str) -> npt.NDArray[np.float64]:
        return np.sum([wi * s[key] for wi, s in zip(w, per_episode, strict=True)], axis=0)

    mean = weighted("mean")
    second = np.sum(
        [wi * (s["std"] ** 2 + s["mean"] ** 2) for wi, s in zip(w, per_episode, strict=True)],
        axis=0,
    )
    out: Stats = {
        "min": np.min([s["min"] for s in per_episode], axis=0),
        "max": np.max([s["max"] for s in per_episode], axis=0),
        "mean": mean,
        "std": np.sqrt(np.maximum(second - mean**2, 0.0)),
        "count": np.array([total]),
    }
    for name in QUANTILES:
        out[name] = weighted(name)
    return out


def to_json(stats: dict[str, Stats]) -> dict[str, dict[str, Any]]:
    return {k: {n: np.asarray(v).tolist() for n, v in s.items()} for k, s in stats.items()}


def from_json(obj: dict[str, dict[str, Any]]) -> dict[str, Stats]:
    return {k: {n: np.asarray(v, dtype=np.float64) for n, v in s.items()} for k, s in obj.items()}

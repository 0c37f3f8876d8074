"""K-means clustering of UE positions in local metres: one cluster per available UAV-BS.

Why metres: K-means minimises squared Euclidean distance, and a degree of
longitude is ~25 % shorter than a degree of latitude at Beijing, so clustering
raw lat/lon would stretch clusters east-west. Callers project with
:class:`gcs.geo.LocalFrame` first.

Edge cases have one defined behaviour each:

* zero UEs -> zero clusters (``n_clusters_ == 0``, empty labels);
* fewer distinct UE positions than UAVs (few UEs, or duplicates) -> one cluster
  per distinct position, ``n_clusters_ < n_clusters``: the spare UAV-BSs get no
  target rather than a duplicate one;
* one UAV -> one cluster, the centroid.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits  # scikit-learn's own dependency


def _as_xy(xy_m: ArrayLike) -> NDArray[np.float64]:
    xy = np.asarray(xy_m, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"expected an (N, 2) array of local metres, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("UE positions contain NaN or infinity")
    return xy


class UEClusterer:
    """Deterministic K-means of UE positions (scikit-learn style).

    Parameters
    ----------
    n_clusters : int
        Wanted clusters: the number of available UAV-BSs.
    seed : int
        ``random_state`` of the k-means++ initialisation; same input and seed give the same clusters.
    n_init : int
        K-means restarts (best inertia wins); 1, as scikit-learn's "auto" does for k-means++,
        keeps N = 1e4, n = 50 well inside the 1 s planning budget.
    n_threads : int or None
        OpenMP threads for K-means; default 1. On the shared 2-core machine, threads spin
        against the other processes: N = 1e4, n = 50 took 0.55 s with 2 threads, 0.07 s with 1.
        ``None`` leaves scikit-learn's default.

    Attributes (after :meth:`fit`)
    ------------------------------
    n_clusters_ : int
        Clusters actually made: ``min(n_clusters, distinct positions)``.
    labels_ : (N,) int array
    cluster_centers_ : (n_clusters_, 2) array, local metres.

    >>> c = UEClusterer(2, seed=0).fit([[0, 0], [1, 0], [100, 0], [101, 0]])
    >>> sorted(c.cluster_centers_[:, 0].round(1).tolist())
    [0.5, 100.5]
    """

    def __init__(self, n_clusters: int, seed: int = 0, n_init: int = 1, n_threads: int | None = 1) -> None:
        self.n_clusters = n_clusters
        self.seed = seed
        self.n_init = n_init
        self.n_threads = n_threads

    def fit(self, xy_m: ArrayLike) -> UEClusterer:
        if self.n_clusters < 1:
            raise ValueError(f"n_clusters must be >= 1, got {self.n_clusters}")
        xy = _as_xy(xy_m)
        if len(xy) == 0:
            self.n_clusters_ = 0
            self.labels_ = np.zeros(0, dtype=int)
            self.cluster_centers_ = np.zeros((0, 2))
            return self
        distinct, inverse = np.unique(xy, axis=0, return_inverse=True)
        inverse = np.asarray(inverse).reshape(-1)
        k = min(self.n_clusters, len(distinct))
        if k == len(distinct):
            # Every distinct position is its own cluster: exact, no K-means needed.
            self.n_clusters_ = k
            self.labels_ = inverse.astype(int)
            self.cluster_centers_ = distinct.copy()
            return self
        # Elkan's triangle-inequality bounds pay off with many centres (N = 1e5, n = 200: 7.5 s -> 4.9 s).
        km = KMeans(
            n_clusters=k, n_init=self.n_init, random_state=self.seed, algorithm="elkan" if k >= 100 else "lloyd"
        )
        with warnings.catch_warnings(), threadpool_limits(self.n_threads):
            warnings.simplefilter("ignore")  # ConvergenceWarning on heavy duplicates is expected and harmless
            km.fit(xy)
        labels = km.labels_.astype(int)
        # K-means can, rarely, leave a cluster empty; renumber so labels are 0..k'-1 with no gaps.
        used, labels = np.unique(labels, return_inverse=True)
        self.n_clusters_ = len(used)
        self.labels_ = labels.reshape(-1).astype(int)
        self.cluster_centers_ = np.asarray(km.cluster_centers_)[used]
        return self

    def fit_predict(self, xy_m: ArrayLike) -> NDArray[np.int_]:
        return self.fit(xy_m).labels_


def cluster_ues(
    xy_m: ArrayLike, n_clusters: int, seed: int = 0, n_init: int = 1
) -> tuple[NDArray[np.int_], NDArray[np.float64]]:
    """Labels and centres (local metres) of :class:`UEClusterer`."""
    c = UEClusterer(n_clusters, seed=seed, n_init=n_init).fit(xy_m)
    return c.labels_, c.cluster_centers_

"""Every PNG owks draws (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from owks_cli.io.atomic import replacing  # noqa: E402


def _save(fig, path: Path) -> Path:
    path = Path(path)
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)
    return path


def mpso_traces(gbest: np.ndarray, best_fitness: np.ndarray, title: str, path: Path) -> Path:
    """The paper's Fig. 7a/b: global best alpha and best fitness per iteration, one line per run.

    gbest, best_fitness : (R, T + 1) float arrays
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    it = np.arange(gbest.shape[1])
    for r in range(len(gbest)):
        a.plot(it, gbest[r], lw=1)
        b.plot(it, best_fitness[r], lw=1)
    a.set(xlabel="iteration", ylabel="alpha (global best)", title=f"{title}: alpha")
    b.set(xlabel="iteration", ylabel="best fitness", title=f"{title}: fitness", yscale="log" if
          np.all(best_fitness > 0) else "linear")
    return _save(fig, path)


def pr_curves(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, title: str = "") -> Path:
    """Precision-recall curves of several descriptors on one plot (the paper's Fig. 9)."""
    fig, ax = plt.subplots(figsize=(6, 5))
    for name, (recall, precision) in curves.items():
        ax.plot(recall, precision, marker=".", lw=1.2, label=name)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def embedding_plot(panels: dict[str, np.ndarray], labels, path: Path, title: str = "") -> Path:
    """2-D embeddings side by side, points coloured and labelled by class (the paper's Fig. 8 / 7c-d).

    panels : name -> (N, 2) float array
    """
    labels = np.asarray(labels)
    classes = sorted(set(labels.tolist()))
    cmap = plt.get_cmap("tab10" if len(classes) <= 10 else "tab20")
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4.5), squeeze=False)
    for ax, (name, Y) in zip(axes[0], panels.items()):
        for j, c in enumerate(classes):
            sel = labels == c
            ax.scatter(Y[sel, 0], Y[sel, 1], s=18, color=cmap(j % cmap.N), label=str(c))
        ax.set(title=name, xticks=[], yticks=[])
    axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1, 0.5))
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def keypoint_picture(V: np.ndarray, F: np.ndarray, values: np.ndarray, keypoints: np.ndarray, path: Path,
                     title: str = "") -> Path:
    """The mesh from two sides, faces coloured by a per-vertex value, keypoints as red dots (Fig. 7 top)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    face_val = values[F].mean(axis=1)
    norm = plt.Normalize(np.quantile(values, 0.01), np.quantile(values, 0.99))
    colours = plt.get_cmap("viridis")(norm(face_val))
    # Principal axes: the two largest extents span the picture, seen along the thinnest one from both sides.
    C = V - V.mean(0)
    _, _, Wt = np.linalg.svd(C, full_matrices=False)
    P = C @ Wt.T
    lo, hi = P.min(0), P.max(0)
    fig = plt.figure(figsize=(10, 5))
    for j, elev in enumerate((90, -90)):
        ax = fig.add_subplot(1, 2, j + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(P[F], facecolors=colours, edgecolor="none"))
        k = P[keypoints]
        ax.scatter(k[:, 0], k[:, 1], k[:, 2], color="red", s=30, depthshade=False)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
        ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))
        ax.view_init(elev=elev, azim=-90)
        ax.set_axis_off()
    fig.suptitle(title or f"{len(keypoints)} keypoints")
    return _save(fig, path)


def fusion_picture(best_fitness: np.ndarray, weights: dict[str, float], title: str, path: Path) -> Path:
    """The fusion's MPSO: best fitness per iteration, one line per run (like Fig. 7b), and the weights kept.

    best_fitness : (R, T + 1) float array
    weights : descriptor -> weight
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    it = np.arange(best_fitness.shape[1])
    for r in range(len(best_fitness)):
        a.plot(it, best_fitness[r], lw=1, label=f"run {r}")
    a.set(xlabel="iteration", ylabel="1 - training score (global best)", title=f"{title}: fitness")
    a.legend(fontsize=7, ncol=2)
    names = list(weights)
    b.barh(np.arange(len(names)), [weights[n] for n in names], color="tab:blue")
    b.set_yticks(np.arange(len(names)), names, fontsize=8)
    b.invert_yaxis()
    b.set(xlabel="weight (of the distance divided by its training median)", title="weights kept")
    return _save(fig, path)

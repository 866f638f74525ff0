"""Every PNG owks draws (matplotlib, headless Agg backend).

Each picture has a builder ``*_figure(...)`` that returns the open :class:`matplotlib.figure.Figure` (the
caller closes it; the tests inspect it) and a writer of the same arguments plus ``path`` that saves it as a
PNG atomically and returns the path: ``mpso_traces``, ``pr_curves``, ``embedding_plot``,
``keypoint_picture``, ``fusion_picture``, ``ranked_lists_picture``.

Styles: curve ``i`` of a plot (a descriptor, a run) gets ``curve_style(i)``: a (colour, line style, marker)
triple, unique for the first 180 indices, with colour and line style already unique as a pair for the
first 20; class ``j`` of an embedding gets ``class_style(j)``: a (colour, marker) pair, unique for the first
180 classes, colours unique for the first 20.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
# Every label owks draws is text: a '$' in a mesh or class name must not be parsed as mathtext (a pyparsing error)
matplotlib.rcParams["text.parse_math"] = False
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

from owks_cli.io.atomic import replacing  # noqa: E402

#: 20 colours that read as different on white: tab10, then ten darker / more saturated ones.
PALETTE = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
    "#000000", "#800000", "#000075", "#808000", "#469990", "#f032e6", "#daa520", "#6b8e23", "#4b0082", "#fa8072",
)
#: Line styles of curves: solid, dashed, dash-dot, dotted (gcd with len(PALETTE) is 4, so colour + style pairs
#: repeat only after 20 curves).
LINESTYLES = ("-", (0, (5, 2)), (0, (6, 2, 1.5, 2)), (0, (1.5, 1.5)))
#: Marker shapes (9: coprime with 20, so colour + marker pairs repeat only after 180 entries).
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", "*")

#: Tags (``artist.get_gid()``) of what the tests and callers look for in a figure.
GID_BOUND = "search-bound"
GID_KEPT = "alpha-kept"
GID_OTHERS = "not-highlighted"
GID_WRONG = "wrong-class"
GID_RIGHT = "right-class"
GID_QUERY = "query"
GID_NEAR = "keypoint-near"
GID_FAR = "keypoint-far"


def curve_style(i: int) -> tuple[str, object, str]:
    """(colour, line style, marker) of curve ``i``: colour + line style unique for i < 20, all three for i < 180."""
    return PALETTE[i % len(PALETTE)], LINESTYLES[i % len(LINESTYLES)], MARKERS[i % len(MARKERS)]


def class_style(j: int) -> tuple[str, str]:
    """(colour, marker) of class ``j``: colours unique for j < 20, the pair for j < 180 (SHREC'11 has 30)."""
    return PALETTE[j % len(PALETTE)], MARKERS[j % len(MARKERS)]


def _save(fig, path: Path, dpi: int = 110, tight: bool = True, compress_level: int = 6) -> Path:
    """Write ``fig`` as a PNG atomically and close it; ``tight=False`` skips the extra draw of a tight box,
    ``compress_level`` is zlib's (1: about half the encoding time of 6, files ~20 % larger)."""
    path = Path(path)
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None, format="png",
                        pil_kwargs={"compress_level": compress_level})
    finally:
        plt.close(fig)
    return path


def _short(text, width: int) -> str:
    """``text`` on one line of at most ``width`` characters (an ellipsis in the middle where cut)."""
    text = " ".join(str(text).split())
    if len(text) <= width:
        return text
    head = (width - 1) // 2 + (width - 1) % 2
    return text[:head] + "\u2026" + text[len(text) - (width - 1 - head):]


def _wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(str(text), width, break_on_hyphens=False)) or str(text)


# --- MPSO -----------------------------------------------------------------------------------------------------


def _bound_pair(bounds) -> tuple[float, float] | None:
    """(lo, hi) of alpha from MPSO bounds: two floats, or two per-dimension sequences (alpha is dimension 0)."""
    if bounds is None:
        return None
    lo, hi = bounds
    lo, hi = (float(np.ravel(v)[0]) for v in (lo, hi))
    return (lo, hi) if np.isfinite(lo) and np.isfinite(hi) else None


def mpso_figure(gbest: np.ndarray, best_fitness: np.ndarray, title: str, bounds=None, kept: float | None = None):
    """Figure of :func:`mpso_traces` (not saved)."""
    gbest, best_fitness = np.atleast_2d(gbest), np.atleast_2d(best_fitness)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    it = np.arange(gbest.shape[1])
    for r in range(len(gbest)):
        colour, ls, marker = curve_style(r)
        kw = dict(color=colour, ls=ls, lw=1.3, alpha=0.9, marker=marker, ms=4,
                  markevery=(r % 5, max(1, len(it) // 6)), label=f"run {r}")
        a.plot(it, gbest[r], **kw)
        b.plot(it[:best_fitness.shape[1]], best_fitness[r], **kw)
    pair = _bound_pair(bounds)
    if pair is not None:
        for k, v in enumerate(pair):
            a.axhline(v, color="0.35", ls=(0, (4, 3)), lw=1.0, zorder=1, gid=GID_BOUND,
                      label=f"search bounds [{pair[0]:g}, {pair[1]:g}]" if k == 0 else None)
        span = pair[1] - pair[0]
        a.set_ylim(pair[0] - 0.04 * span, pair[1] + 0.04 * span)
    if kept is not None:
        a.axhline(kept, color="#c00000", lw=2.0, zorder=4, gid=GID_KEPT, label=f"alpha kept: {kept:.3g}")
    a.set(xlabel="iteration", ylabel="alpha (global best)", title="global best alpha")
    log = bool(np.all(np.isfinite(best_fitness)) and np.all(best_fitness > 0))
    b.set(xlabel="iteration", ylabel="best fitness" + (" (log scale)" if log else ""), title="best fitness",
          yscale="log" if log else "linear")
    if log:
        # The log scale's own labels are mathtext, which owks turns off (text.parse_math): plain numbers instead, the
        # minor ticks labelled only within a decade, where no major tick may fall.
        plain = FuncFormatter(lambda v, _: f"{v:.3g}")
        b.yaxis.set_major_formatter(plain)
        b.yaxis.set_minor_formatter(plain if best_fitness.max() < 10 * best_fitness.min() else NullFormatter())
    for ax in (a, b):
        ax.grid(alpha=0.3)
    handles, names = a.get_legend_handles_labels()
    fig.legend(handles, names, loc="outside right upper", fontsize=8, ncol=1 if len(names) <= 14 else 2,
               handlelength=3, title="MPSO runs", title_fontsize=8)
    fig.suptitle(title)
    return fig


def mpso_traces(gbest: np.ndarray, best_fitness: np.ndarray, title: str, path: Path, bounds=None,
                kept: float | None = None) -> Path:
    """The paper's Fig. 7a/b: global best alpha and best fitness per iteration, one line per run.

    gbest, best_fitness : (R, T + 1) float arrays
    title : the figure's title (e.g. the MPSO target)
    bounds : optional (lo, hi) of the search (``MPSOParams.bounds``, the ``"bounds"`` of an optimize result):
        two floats, or two per-dimension sequences (dimension 0, alpha, is drawn); drawn as dashed horizontal
        lines on the alpha panel, which is then scaled to the box
    kept : optional alpha the result keeps (its ``alpha_opt``, the runs' mean): a solid red line on the alpha panel,
        so the runs' ends read against it
    """
    return _save(mpso_figure(gbest, best_fitness, title, bounds, kept), path)


# --- precision-recall -----------------------------------------------------------------------------------------


def pr_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str = "", highlight=None):
    """Figure of :func:`pr_curves` (not saved)."""
    fig, ax = plt.subplots(figsize=(6.4, 5), layout="constrained")
    shown = [n for n in curves if highlight is None or n in highlight]
    others = [n for n in curves if n not in shown]
    for name in others:
        ax.plot(*curves[name], color="0.78", lw=0.8, zorder=2, gid=GID_OTHERS, label="_nolegend_")
    n = len(shown)
    for i, name in enumerate(shown):
        recall, precision = curves[name]
        colour, ls, marker = curve_style(i)
        m = len(np.atleast_1d(recall))
        step = max(1, min(5, m // 4))
        # Markers at offset positions and the first curve on top (lines drawn later lie above earlier ones):
        # curves that coincide still show every colour, marker and the gaps of each dash pattern.
        ax.plot(recall, precision, color=colour, ls=ls, lw=2.2 if others else 1.5, alpha=0.9, marker=marker, ms=5,
                markevery=(i % step, step), zorder=3 + (n - i) / max(n, 1), label=str(name))
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    if n:
        handles, _ = ax.get_legend_handles_labels()
        if others:
            handles.append(Line2D([], [], color="0.78", lw=0.8, label=f"the other {len(others)} (grey)"))
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0, fontsize=8,
                  ncol=1 if len(handles) <= 16 else 2, handlelength=3.2)
    return fig


def pr_curves(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, title: str = "",
              highlight=None) -> Path:
    """Precision-recall curves of several descriptors on one plot (the paper's Fig. 9).

    curves : descriptor -> (recall, precision), each (levels,) float arrays, in the order drawn; the first is drawn
        on top
    title : what was scored, e.g. "test split, 60 shapes"
    highlight : optional collection of the descriptors to tell apart (e.g. the best few): drawn bold, each with its
        own style and a legend entry; the rest thin and light grey behind them, one legend entry for all (15 styled
        curves on one plot cannot be told apart). None: every curve styled.
    Every styled curve has its own (colour, line style, marker) (:func:`curve_style`); the legend is outside the axes.
    """
    return _save(pr_figure(curves, title, highlight), path)


# --- embeddings -----------------------------------------------------------------------------------------------


def embedding_figure(panels: dict[str, np.ndarray], labels, title: str = "", ncols: int = 4,
                     legend_title: str = "class"):
    """Figure of :func:`embedding_plot` (not saved)."""
    labels = np.asarray(labels)
    classes = sorted(set(labels.tolist()))
    n = max(len(panels), 1)
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.5 * ncols + 0.4, 3.4 * nrows + 0.5), squeeze=False,
                             layout="constrained")
    size = 32 if len(labels) <= 200 else 12
    for ax, (name, Y) in zip(axes.flat, panels.items()):
        Y = np.asarray(Y, dtype=float).reshape(len(labels), -1)
        if Y.shape[1] < 2:
            Y = np.column_stack([Y[:, 0] if Y.shape[1] else np.zeros(len(Y)), np.zeros(len(Y))])
        for j, c in enumerate(classes):
            sel = labels == c
            colour, marker = class_style(j)
            ax.scatter(Y[sel, 0], Y[sel, 1], s=size, color=colour, marker=marker, alpha=0.85, linewidths=0.3,
                       edgecolors="white", label=str(c))
        ax.set_title(_wrap(name, 36), fontsize=10)
        ax.set(xticks=[], yticks=[])
        ax.set_aspect("equal", adjustable="datalim")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_axis_off()
    handles = [Line2D([], [], ls="none", marker=class_style(j)[1], color=class_style(j)[0], ms=6, label=str(c))
               for j, c in enumerate(classes)]
    if handles:
        fig.legend(handles=handles, loc="outside right upper", fontsize=8, ncol=1 if len(handles) <= 16 else 2,
                   title=legend_title or None, title_fontsize=8, handletextpad=0.3, columnspacing=0.8)
    if title:
        fig.suptitle(title)
    return fig


def embedding_plot(panels: dict[str, np.ndarray], labels, path: Path, title: str = "", ncols: int = 4,
                   legend_title: str = "class") -> Path:
    """2-D embeddings in a grid, points coloured and shaped by class (the paper's Fig. 8 / 7c-d).

    panels : name -> (N, 2) float array, one panel each (any number: ``ncols`` per row, default 4)
    labels : (N,) class of each point; one legend for all panels, outside them (:func:`class_style`)
    legend_title : the legend's heading ("shape" where ``labels`` are mesh ids, as for keypoints; "": none)
    """
    return _save(embedding_figure(panels, labels, title, ncols, legend_title), path)


# --- meshes ---------------------------------------------------------------------------------------------------


def _principal_frame(V: np.ndarray) -> np.ndarray:
    """Vertices in their principal axes (largest extent first), signs fixed by the third moment (right-handed)."""
    C = np.asarray(V, dtype=float)[:, :3]
    C = C - C.mean(0)
    _, _, Wt = np.linalg.svd(C, full_matrices=False)
    P = C @ Wt.T
    if P.shape[1] < 3:
        P = np.column_stack([P, np.zeros((len(P), 3 - P.shape[1]))])
    s = np.sign(np.sum(P[:, :2] ** 3, axis=0))
    s[s == 0] = 1
    P[:, :2] *= s
    if P.shape[1] >= 3 and np.linalg.det(Wt) * s.prod() < 0:  # keep the frame right-handed: no mirror images
        P[:, 2] *= -1
    return P


def keypoint_figure(V: np.ndarray, F: np.ndarray, values: np.ndarray, keypoints: np.ndarray, title: str = "",
                    value_label: str = "OWKS(s, e1)"):
    """Figure of :func:`keypoint_picture` (not saved)."""
    values = np.asarray(values, dtype=float)
    keypoints = np.asarray(keypoints, dtype=int)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    face_val = values[F].mean(axis=1)
    vmin, vmax = (float(q) for q in np.quantile(values, [0.01, 0.99]))
    if not vmax > vmin:  # constant values: a colour bar still needs a range
        vmin, vmax = vmin - 0.5 * max(abs(vmin), 1e-12), vmax + 0.5 * max(abs(vmax), 1e-12)
    norm = plt.Normalize(vmin, vmax)
    cmap = plt.get_cmap("viridis")
    # Principal axes: the two largest extents span the picture, seen along the thinnest one from both sides.
    P = _principal_frame(V)
    # A fixed layout: the constrained one and a tight bounding box (a second draw) were 0.24 of the 0.43 s a SHREC'11
    # picture took, drawn for every mesh.
    fig = plt.figure(figsize=(10.8, 5))
    k = P[keypoints].reshape(-1, 3)
    outward = _outward(P, F)
    for j, (toward, side) in enumerate(((1, "front"), (-1, "back"))):
        ax = fig.add_axes((0.01 + 0.43 * j, 0.1, 0.42, 0.8))
        # The back is the front turned about the vertical axis: x mirrored.
        flip = np.array([toward, 1.0])
        _painted(ax, P, F, toward, flip, face_val, cmap, (vmin, vmax), outward)
        # Keypoints over the surface: filled on the half facing the viewer (the thinnest axis' sign), hollow on the
        # far half.
        near = k[:, 2] * toward >= 0
        # Marker lines, not scatter collections (a quarter of the figure's build time): sizes are diameters, sqrt of
        # scatter's areas 34 and 26.
        ax.plot(*(k[near, :2] * flip).T, ls="none", marker="o", ms=5.8, mfc="red", mec="white", mew=0.6, zorder=3,
                gid=GID_NEAR)
        ax.plot(*(k[~near, :2] * flip).T, ls="none", marker="o", ms=5.1, mfc="none", mec="red", mew=1.0, zorder=2,
                gid=GID_FAR)
        _bare(ax, P[:, :2] * flip)
        ax.set_title(side, fontsize=9)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, cax=fig.add_axes((0.88, 0.2, 0.016, 0.6), label="<colorbar>"))
    cb.set_label(f"{value_label} (per vertex; 1st-99th percentile)" if value_label else "value per vertex")
    fig.legend(handles=[Line2D([], [], ls="none", marker="o", color="red", mec="white", ms=6,
                               label="keypoint (near side)"),
                        Line2D([], [], ls="none", marker="o", mfc="none", mec="red", ms=5,
                               label="keypoint (far side)")],
               loc="lower center", bbox_to_anchor=(0.44, 0.0), fontsize=8, frameon=False, ncol=2)
    fig.suptitle(title or f"{len(keypoints)} keypoints", x=0.44)
    return fig


def keypoint_picture(V: np.ndarray, F: np.ndarray, values: np.ndarray, keypoints: np.ndarray, path: Path,
                     title: str = "", value_label: str = "OWKS(s, e1)") -> Path:
    """The mesh from two sides, faces coloured by a per-vertex value, keypoints as red dots (Fig. 7 top).

    value_label : the name of ``values`` on the colour bar beside the two views
    """
    # Drawn for every mesh of a collection: the quicker zlib level (SHREC'11: 40 -> 20 ms, 161 -> 196 kB a picture).
    return _save(keypoint_figure(V, F, values, keypoints, title, value_label), path, tight=False, compress_level=1)


_LIGHT = np.array([-0.35, 0.45, 1.0]) / np.linalg.norm([-0.35, 0.45, 1.0])


def _outward(P: np.ndarray, F: np.ndarray) -> int:
    """+1 / -1 when the faces are consistently oriented (no directed edge twice) with normals out / in by the
    signed volume; 0 when orientation cannot be trusted (then no face may be culled)."""
    if len(F) == 0:
        return 0
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    codes = np.sort(edges[:, 0] * (int(F.max()) + 1) + edges[:, 1])
    if np.any(codes[1:] == codes[:-1]):
        return 0
    T = P[F]
    volume = np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])).sum()
    scale = np.ptp(P, axis=0).prod()
    return 0 if not abs(volume) > 1e-6 * scale else int(np.sign(volume))


def draw_mesh(ax, V: np.ndarray, F: np.ndarray, colour=(0.72, 0.72, 0.72)) -> None:
    """The mesh on 2-D axes, seen along its thinnest principal axis: grey faces flat-shaded by the face normal.

    Orthographic projection, two-sided lighting (|n . l|: face orientation does not matter), painter's
    algorithm (:func:`_painted`).
    """
    from matplotlib.colors import LinearSegmentedColormap

    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    P = _principal_frame(V)
    T = P[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    length = np.linalg.norm(n, axis=1)
    shade = 0.18 + 0.82 * np.abs(n @ _LIGHT) / np.where(length > 0, length, 1.0)
    cmap = LinearSegmentedColormap.from_list("shade", [(0, 0, 0), tuple(colour)])
    _painted(ax, P, F, 1, np.ones(2), shade, cmap, (0.0, 1.0), _outward(P, F))
    _bare(ax, P[:, :2])


def _painted(ax, P: np.ndarray, F: np.ndarray, toward: int, flip: np.ndarray, face_values: np.ndarray, cmap,
             clim: tuple[float, float], side: int) -> None:
    """Faces ``F`` of the points ``P`` (n, 3) seen orthographically from ``z = toward * inf``, coloured by
    ``face_values`` (nF,), on 2-D axes at ``(x, y) * flip``.

    Painter's algorithm: faces drawn far to near; faces turned away from the viewer skipped when the orientation is
    consistent (``side``, :func:`_outward` of the faces, nonzero); degenerate faces skipped. Drawn as one Gouraud
    triangle mesh with a constant value per face (one call, no path per face): about 15x quicker to build than a
    PolyCollection and far quicker than mplot3d (a 9.5k-vertex keypoint picture: 0.9 s with mplot3d).
    """
    from matplotlib.collections import TriMesh
    from matplotlib.tri import Triangulation

    T = P[F]  # (nF, 3, 3)
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    order = np.argsort(toward * T[:, :, 2].mean(1), kind="stable")  # far faces first
    if side:
        order = order[side * toward * n[order, 2] >= 0]
    order = order[np.linalg.norm(n[order], axis=1) > 0]
    if not len(order):
        return
    xy = (T[order, :, :2] * flip).reshape(-1, 2)
    tri = Triangulation(xy[:, 0], xy[:, 1], np.arange(len(xy)).reshape(-1, 3))
    mesh = TriMesh(tri, array=np.repeat(face_values[order], 3), cmap=cmap, antialiased=False)
    mesh.set_clim(*clim)
    ax.add_collection(mesh, autolim=False)


def _bare(ax, xy: np.ndarray) -> None:
    """Equal-aspect axes around the points ``xy`` (n, 2), without ticks or spines."""
    ax.update_datalim(np.array([xy.min(0), xy.max(0)]))
    ax.margins(0.04)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    # No ticks (else placing the title measures them) and no axis drawn (the empty axes took ~35 ms of a keypoint
    # picture's draw).
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_axis_off()


def _frame(ax, colour, gid: str, lw: float = 2.6) -> Rectangle:
    rect = Rectangle((0, 0), 1, 1, transform=ax.transAxes, fill=False, edgecolor=colour, linewidth=lw,
                     clip_on=False, gid=gid, zorder=10)
    ax.add_patch(rect)
    return rect


def ranked_lists_figure(queries: list[dict], title: str = "", frame_correct: bool = True,
                        other: str = "other class than the query"):
    """Figure of :func:`ranked_lists_picture` (not saved)."""
    nrows = len(queries)
    ncols = max([len(q["results"]) for q in queries] + [1])
    if nrows == 0:
        fig = plt.figure(figsize=(4, 1))
        fig.text(0.5, 0.5, "no queries", ha="center", va="center")
        if title:
            fig.suptitle(title)
        return fig
    cell, head = 1.55, 0.85  # inches: a thumbnail; the title and the legend above the rows
    width, height = cell * (ncols + 1.15) + 0.3, (cell + 0.42) * nrows + head
    fig = plt.figure(figsize=(width, height))
    gs = fig.add_gridspec(nrows, ncols + 2, width_ratios=[1, 0.15] + [1] * ncols, wspace=0.12, hspace=0.3,
                          left=0.15 / width, right=1 - 0.15 / width, bottom=0.1 / height, top=1 - head / height)
    for r, q in enumerate(queries):
        qV, qF, qlabel, qid = q["query"][:4]
        ax = fig.add_subplot(gs[r, 0])
        draw_mesh(ax, qV, qF, colour=(0.62, 0.72, 0.88))
        ax.set_title(f"query {_short(qid, 16)}\n{_short(qlabel, 22)}", fontsize=7, fontweight="bold", pad=2)
        _frame(ax, "#1f4e9a", GID_QUERY, lw=1.6)
        for k, (V, F, label, mid, dist) in enumerate(q["results"]):
            ax = fig.add_subplot(gs[r, k + 2])
            wrong = str(label) != str(qlabel)
            draw_mesh(ax, V, F)
            ax.set_title(f"{k + 1}. {_short(mid, 20)}\n{_short(label, 12)}, d = {float(dist):.3g}", fontsize=7,
                         pad=2, color="#b00000" if wrong else "black")
            if wrong:
                _frame(ax, "#d00000", GID_WRONG)
            elif frame_correct:
                _frame(ax, "#2ca02c", GID_RIGHT, lw=1.4)
    handles = [Patch(facecolor="none", edgecolor="#1f4e9a", lw=1.6, label="query"),
               Patch(facecolor="none", edgecolor="#d00000", lw=2.6, label=other)]
    if frame_correct:
        handles.insert(1, Patch(facecolor="none", edgecolor="#2ca02c", lw=1.4, label="same class"))
    fig.suptitle(title or f"top {ncols} results of {nrows} queries", y=1 - 0.06 / height, va="top")
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.32 / height), ncol=len(handles),
               fontsize=8, frameon=False)
    return fig


def ranked_lists_picture(queries: list[dict], path: Path, title: str = "", frame_correct: bool = True,
                         dpi: int = 110, other: str = "other class than the query") -> Path:
    """Ranked lists as pictures (like the paper's Tables 5 and 6): one row per query, the query then its results.

    queries : [{"query": (V, F, label, mesh_id), "results": [(V, F, label, mesh_id, distance), ...]}, ...],
        results best first (e.g. the top 6); V (n, 3) float, F (m, 3) int
    Each mesh is a small flat-shaded grey picture seen along its thinnest principal axis (:func:`draw_mesh`),
    captioned with its rank, id, label and distance; results of another class than the query's are framed in
    red (and tinted), those of the query's class in green (``frame_correct=False``: unframed). An empty list
    draws "no queries". About 0.1 s per 10k-face mesh. ``other``: the legend of the red frame (a new shape's query
    has no class of its own: it is captioned with its predicted one, which the frames compare with).
    """
    return _save(ranked_lists_figure(queries, title, frame_correct, other), path, dpi=dpi, tight=False)


# --- fusion ---------------------------------------------------------------------------------------------------


def fusion_figure(best_fitness: np.ndarray, weights: dict[str, float], title: str):
    """Figure of :func:`fusion_picture` (not saved)."""
    best_fitness = np.atleast_2d(best_fitness)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]}, layout="constrained")
    it = np.arange(best_fitness.shape[1])
    for r in range(len(best_fitness)):
        colour, ls, marker = curve_style(r)
        a.plot(it, best_fitness[r], color=colour, ls=ls, lw=1.3, alpha=0.9, marker=marker, ms=4,
               markevery=(r % 5, max(1, len(it) // 6)), label=f"run {r}")
    a.set(xlabel="iteration", ylabel="1 - training score (global best)", title=f"{title}: fitness")
    a.grid(alpha=0.3)
    if len(best_fitness):
        a.legend(fontsize=7, ncol=2, handlelength=3)
    names = list(weights)
    b.barh(np.arange(len(names)), [weights[n] for n in names], color="tab:blue")
    b.set_yticks(np.arange(len(names)), names, fontsize=8)
    b.invert_yaxis()
    b.set(xlabel="weight (of the distance divided\nby its training median)", title="weights kept")
    return fig


def fusion_picture(best_fitness: np.ndarray, weights: dict[str, float], title: str, path: Path) -> Path:
    """The fusion's MPSO: best fitness per iteration, one line per run (like Fig. 7b), and the weights kept.

    best_fitness : (R, T + 1) float array
    weights : descriptor -> weight
    """
    return _save(fusion_figure(best_fitness, weights, title), path)

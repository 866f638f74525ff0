"""Figures: every writer leaves a real PNG, and each figure has what a reader needs (checked on its artists)."""

from __future__ import annotations

import time

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from owks_cli.io import figures

from conftest import icosphere


def _png_ok(path, min_bytes: int = 5000):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > min_bytes, (path, len(data))


def _pixels(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(float) / 255


def _dash(line) -> str:
    return str(line._unscaled_dash_pattern) if line.get_linestyle() != "-" else "solid"


def _curves(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    rec = np.arange(1, 21) / 20
    return {f"d{i}": (rec, np.clip(1 - rec * (0.2 + 0.03 * i) + 0.02 * rng.standard_normal(20), 0, 1))
            for i in range(n)}


def _drawn_texts(fig) -> list:
    """Visible, non-empty Text artists the figure draws; tick labels only for ticks inside the view."""
    ticks, shown = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(1.0, abs(hi - lo))
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                for lab in (tick.label1, tick.label2):
                    ticks.add(id(lab))
                    if lab.get_visible() and lo - eps <= tick.get_loc() <= hi + eps and ax.axison:
                        shown.append(lab)
    others = {id(t): t for t in fig.findobj(Text) if id(t) not in ticks}.values()
    return [t for t in [*others, *shown] if t.get_visible() and str(t.get_text()).strip()]


def _no_overlapping_texts(fig):
    """No two texts of the figure (titles, labels, tick labels, legend entries) overlap."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [(t.get_text(), t.get_window_extent(r)) for t in _drawn_texts(fig)]
    assert len(boxes) > 2
    for i, (ti, bi) in enumerate(boxes):
        for tj, bj in boxes[i + 1:]:
            inter = bi.intersection(bi, bj)
            assert inter is None or inter.width * inter.height < 1.0, (ti, tj)


# --- styles ---------------------------------------------------------------------------------------------------


def test_curve_styles_are_unique():
    pairs = {(c, str(ls)) for c, ls, _ in map(figures.curve_style, range(20))}
    triples = {(c, str(ls), m) for c, ls, m in map(figures.curve_style, range(180))}
    assert len(pairs) == 20 and len(triples) == 180
    assert len({figures.class_style(j)[0] for j in range(20)}) == 20
    assert len(set(map(figures.class_style, range(180)))) == 180


# --- precision-recall -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 6, 20])
def test_pr_curves_every_curve_has_its_own_style(n, tmp_path):
    curves = _curves(n)
    fig = figures.pr_figure(curves, "test split, 60 shapes")
    try:
        ax = fig.axes[0]
        lines = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        assert [ln.get_label() for ln in lines] == list(curves)
        # Distinct (colour, line style) pairs, the dash pattern as drawn (solid: no pattern); markers too.
        assert len({(to_rgb(ln.get_color()), _dash(ln)) for ln in lines}) == n
        assert len({(to_rgb(ln.get_color()), _dash(ln), ln.get_marker()) for ln in lines}) == n
        if n >= 4:
            assert len({_dash(ln) for ln in lines}) == 4
        assert ax.get_title() == "test split, 60 shapes"
        legend = ax.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == list(curves)
        # The legend lies outside the axes: it covers no curve.
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        assert legend.get_window_extent(r).x0 >= ax.get_window_extent(r).x1
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    _png_ok(figures.pr_curves(curves, tmp_path / "pr.png", title="test split, 60 shapes"))


def test_pr_curves_coincident_curves_both_show(tmp_path):
    """owks exactly on wks (the reported bug): both colours are on the picture, in quantity."""
    rec = np.arange(1, 21) / 20
    prec = 1 - 0.5 * rec
    fig = figures.pr_figure({"owks": (rec, prec), "wks": (rec, prec.copy())})
    try:
        (a, b) = fig.axes[0].get_lines()[:2]
        assert a.get_zorder() > b.get_zorder()  # the first-named curve is on top
        assert a.get_markevery() != b.get_markevery()  # markers of coinciding curves at different points
        img = _pixels(fig)
        for line in (a, b):
            near = np.abs(img - np.array(to_rgb(line.get_color()))).max(axis=2) < 0.12
            assert near.sum() > 150, (line.get_label(), near.sum())
    finally:
        plt.close(fig)


def test_pr_curves_of_15_descriptors_tell_the_highlighted_ones_apart(tmp_path):
    curves = _curves(15)
    best = ["d0", "d1", "d2", "d3"]
    fig = figures.pr_figure(curves, "test split", highlight=best)
    try:
        ax = fig.axes[0]
        grey = [ln for ln in ax.get_lines() if ln.get_gid() == figures.GID_OTHERS]
        styled = [ln for ln in ax.get_lines() if ln.get_gid() != figures.GID_OTHERS]
        assert [ln.get_label() for ln in styled] == best and len(grey) == 11
        assert len({(to_rgb(ln.get_color()), _dash(ln)) for ln in styled}) == 4
        assert min(ln.get_linewidth() for ln in styled) > 2 * max(ln.get_linewidth() for ln in grey)
        assert all(np.ptp(to_rgb(ln.get_color())) == 0 and to_rgb(ln.get_color())[0] > 0.7 for ln in grey)  # light
        assert min(ln.get_zorder() for ln in styled) > max(ln.get_zorder() for ln in grey)
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert texts == [*best, "the other 11 (grey)"]
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    _png_ok(figures.pr_curves(curves, tmp_path / "pr.png", "test split", highlight=best))


# --- embeddings -----------------------------------------------------------------------------------------------


def test_embedding_plot_grid_with_one_legend(tmp_path):
    rng = np.random.default_rng(1)
    labels = np.repeat([f"class{j:02d}" for j in range(30)], 3)
    panels = {f"descriptor-{i}": rng.standard_normal((len(labels), 2)) for i in range(9)}
    fig = figures.embedding_figure(panels, labels, "classical MDS")
    try:
        shown = [ax for ax in fig.axes if ax.axison]
        assert [ax.get_title() for ax in shown] == list(panels)
        assert len(fig.axes) == 12  # 3 rows of 4, the last 3 blank
        rows = {round(ax.get_position().y0, 3) for ax in shown}
        assert len(rows) == 3
        assert not any(ax.get_legend() for ax in fig.axes) and len(fig.legends) == 1
        legend = fig.legends[0]
        assert [t.get_text() for t in legend.get_texts()] == sorted(set(labels))
        styles = {(to_rgb(h.get_color()), h.get_marker()) for h in legend.legend_handles}
        assert len(styles) == 30
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        lb = legend.get_window_extent(r)
        for ax in shown:
            inter = lb.intersection(lb, ax.get_window_extent(r))
            assert inter is None or inter.width * inter.height < 1.0
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    _png_ok(figures.embedding_plot(panels, labels, tmp_path / "mds.png", "classical MDS"))


def test_embedding_plot_single_panel_as_the_keypoint_caller_uses_it(tmp_path):
    rng = np.random.default_rng(2)
    owner = ["cat0"] * 10 + ["cat1"] * 10
    _png_ok(figures.embedding_plot({"cat: keypoints by multi-scale WKS": rng.standard_normal((20, 2))}, owner,
                                   tmp_path / "kp.png"))
    fig = figures.embedding_figure({"kp": rng.standard_normal((20, 2))}, owner, legend_title="shape")
    try:
        assert fig.legends[0].get_title().get_text() == "shape"
    finally:
        plt.close(fig)


# --- MPSO -----------------------------------------------------------------------------------------------------


def _traces(R=4, T=31):
    it = np.arange(T)
    gbest = np.array([np.minimum.accumulate(25 - 15 * (1 - np.exp(-it / (4 + r)))) for r in range(R)])
    fit = np.array([np.minimum.accumulate(np.exp(-it / (6 + r)) + 0.01) for r in range(R)])
    return gbest, fit


def test_mpso_traces_draw_bounds_and_a_run_legend(tmp_path):
    gbest, fit = _traces()
    fig = figures.mpso_figure(gbest, fit, "biped", bounds=(1.0, 30.0))
    try:
        alpha_ax = fig.axes[0]
        bounds = [ln for ln in alpha_ax.get_lines() if ln.get_gid() == figures.GID_BOUND]
        assert sorted(ln.get_ydata()[0] for ln in bounds) == [1.0, 30.0]
        lo, hi = alpha_ax.get_ylim()
        assert lo < 1.0 and hi > 30.0
        texts = [t.get_text() for t in fig.legends[0].get_texts()]
        assert texts[:4] == ["run 0", "run 1", "run 2", "run 3"] and "search bounds" in texts[-1]
        assert fig._suptitle.get_text() == "biped"
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    # Per-dimension bounds (a d-dimensional search): alpha's are drawn.
    fig = figures.mpso_figure(gbest, fit, "x", bounds=((2.0, 0.0), (20.0, 1.0)))
    try:
        ys = sorted(ln.get_ydata()[0] for ln in fig.axes[0].get_lines() if ln.get_gid() == figures.GID_BOUND)
        assert ys == [2.0, 20.0]
    finally:
        plt.close(fig)
    _png_ok(figures.mpso_traces(gbest, fit, "biped", tmp_path / "mpso.png", bounds=(1.0, 30.0)))


def test_mpso_traces_mark_the_alpha_kept_and_label_a_log_axis_in_plain_numbers(tmp_path):
    gbest, fit = _traces()
    fig = figures.mpso_figure(gbest, fit, "biped", bounds=(1.0, 30.0), kept=12.5)
    try:
        alpha_ax, fit_ax = fig.axes[:2]
        [kept] = [ln for ln in alpha_ax.get_lines() if ln.get_gid() == figures.GID_KEPT]
        assert list(kept.get_ydata()) == [12.5, 12.5]
        assert "alpha kept: 12.5" in [t.get_text() for t in fig.legends[0].get_texts()]
        assert fit_ax.get_yscale() == "log"
        fig.canvas.draw()
        labels = [t.get_text() for t in fit_ax.get_yticklabels(which="both") if t.get_text()]
        assert labels and not any("$" in t for t in labels), labels  # no mathtext shown as its source
        assert all(float(t) > 0 for t in labels)
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    # Within a decade the minor ticks carry the labels, as plain numbers too.
    fig = figures.mpso_figure(gbest, 1e-4 * (1 + 0.5 * fit / fit.max()), "star")
    try:
        fig.canvas.draw()
        labels = [t.get_text() for t in fig.axes[1].get_yticklabels(which="both") if t.get_text()]
        assert len(labels) >= 2 and all(float(t) > 0 for t in labels), labels
    finally:
        plt.close(fig)


def test_mpso_traces_old_call_without_bounds(tmp_path):
    gbest, fit = _traces(R=2)
    fig = figures.mpso_figure(gbest, fit, "star")
    try:
        assert not [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == figures.GID_BOUND]
    finally:
        plt.close(fig)
    fit[0, -1] = 0.0  # a zero fitness: linear scale
    _png_ok(figures.mpso_traces(gbest, fit, "star", tmp_path / "mpso.png"))


def test_fusion_picture(tmp_path):
    _, fit = _traces(R=3)
    _png_ok(figures.fusion_picture(fit, {"owks": 0.5, "shapedna": 0.3, "area": 0.2}, "owks-fused",
                                   tmp_path / "fusion.png"))


# --- meshes ---------------------------------------------------------------------------------------------------


def test_keypoint_picture_has_a_labelled_colour_bar(tmp_path):
    V, F = icosphere(3)
    values = V[:, 2]
    kp = np.array([0, 5, 17, 100])
    fig = figures.keypoint_figure(V, F, values, kp, "sphere", value_label="HKS(t)")
    try:
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        assert len(bars) == 1 and bars[0].get_ylabel().startswith("HKS(t)")
        assert fig._suptitle.get_text() == "sphere"
    finally:
        plt.close(fig)
    _png_ok(figures.keypoint_picture(V, F, values, np.array([], int), tmp_path / "none.png"))  # no keypoints
    fig = figures.keypoint_figure(V, F, np.ones(len(V)), kp)  # constant values: still a colour bar
    try:
        bar = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"][0]
        assert bar.get_ylabel().startswith("OWKS(s, e1)")
    finally:
        plt.close(fig)
    _png_ok(figures.keypoint_picture(V, F, values, kp, tmp_path / "kp.png", "sphere: OWKS(s, e1), 4 keypoints"))


def _queries(level=2, rows=3, top=6):
    V, F = icosphere(level)
    ell = V * [1.0, 0.6, 0.3]
    out = []
    for r in range(rows):
        res = [(ell if k % 2 else V, F, "sphere" if (k + r) % 3 else "ellipsoid", f"m{r}{k}", 0.1 * (k + 1))
               for k in range(top)]
        out.append({"query": (V, F, "sphere", f"q{r}"), "results": res})
    return out


def test_ranked_lists_picture_frames_wrong_class_results_in_red(tmp_path):
    queries = _queries()
    wrong = sum(lab != q["query"][2] for q in queries for (_, _, lab, _, _) in q["results"])
    right = sum(len(q["results"]) for q in queries) - wrong
    fig = figures.ranked_lists_figure(queries, "owks: top 6")
    try:
        frames = [p for ax in fig.axes for p in ax.patches if isinstance(p, Rectangle)]
        red = [p for p in frames if p.get_gid() == figures.GID_WRONG]
        assert len(red) == wrong > 0 and all(p.get_edgecolor()[0] > 0.7 > p.get_edgecolor()[1] for p in red)
        assert len([p for p in frames if p.get_gid() == figures.GID_RIGHT]) == right
        assert len([p for p in frames if p.get_gid() == figures.GID_QUERY]) == len(queries)
        assert len(fig.axes) == len(queries) * 7
        titles = [ax.get_title() for ax in fig.axes]
        assert any("m01" in t and "d = 0.2" in t for t in titles) and any("query q0" in t for t in titles)
        # Red frames sit on the results of another class, in reading order.
        first = [p.axes.get_title().split("\n")[0] for p in red][:1]
        k = next(k for k, (_, _, lab, _, _) in enumerate(queries[0]["results"]) if lab != "sphere")
        assert first == [f"{k + 1}. m0{k}"]
        _no_overlapping_texts(fig)
    finally:
        plt.close(fig)
    # Long ids and labels are shortened: captions never run into the row above or the next picture.
    long = [{"query": (*q["query"][:2], "a-rather-long-class-name-" * 2, "query-id-" * 5),
             "results": [(V, F, "another-long-class-name-" * 2, "mesh-identifier-" * 4, 12345.678)
                         for (V, F, *_rest) in q["results"]]} for q in queries]
    fig = figures.ranked_lists_figure(long)
    try:
        _no_overlapping_texts(fig)
        assert all(len(line) <= 28 for ax in fig.axes for line in ax.get_title().split("\n"))
    finally:
        plt.close(fig)
    fig = figures.ranked_lists_figure(queries, frame_correct=False)
    try:
        assert not [p for ax in fig.axes for p in ax.patches if p.get_gid() == figures.GID_RIGHT]
    finally:
        plt.close(fig)
    _png_ok(figures.ranked_lists_picture(queries, tmp_path / "ranked.png", "owks: top 6"), 20000)
    _png_ok(figures.ranked_lists_picture([], tmp_path / "empty.png"), 500)


def test_ranked_lists_picture_draws_the_mesh_shaded(tmp_path):
    """The thumbnail is a shaded shape: grey levels vary inside it, white around it."""
    V, F = icosphere(3)
    fig, ax = plt.subplots(figsize=(2, 2))
    try:
        figures.draw_mesh(ax, V, F)
        img = _pixels(fig)
        grey = img[(img.max(2) - img.min(2) < 0.02) & (img.mean(2) < 0.95)]
        assert len(grey) > 0.2 * img.shape[0] * img.shape[1]
        assert grey.mean(1).std() > 0.03  # shading, not a flat silhouette
    finally:
        plt.close(fig)


def test_ranked_lists_picture_is_quick_for_10k_vertex_meshes(tmp_path):
    V, F = icosphere(5)  # 10242 vertices, 20480 faces
    queries = [{"query": (V, F, "a", f"q{r}"), "results": [(V * [1, 0.6, 0.3], F, "ab"[k % 2], f"m{k}", k / 10)
                                                             for k in range(6)]} for r in range(4)]
    t = time.perf_counter()
    _png_ok(figures.ranked_lists_picture(queries, tmp_path / "big.png"), 20000)
    assert time.perf_counter() - t < 10  # about 1-2 s on one core


def test_keypoint_views_show_the_near_half_of_the_surface():
    """Painter's views from both ends of the thinnest axis: the front draws only faces of the half facing it (back
    faces culled on a consistently oriented mesh), the back only the other half; keypoints are filled on the
    viewer's half."""
    from matplotlib.collections import TriMesh

    V, F = icosphere(3)
    V = V * [3.0, 2.0, 1.0]
    z = figures._principal_frame(V)[:, 2]
    kp = np.array([int(np.argmax(z)), int(np.argmin(z))])
    fig = figures.keypoint_figure(V, F, z, kp)
    try:
        front, back = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        for ax, sign in ((front, 1), (back, -1)):
            (mesh,) = [c for c in ax.collections if isinstance(c, TriMesh)]
            drawn = mesh.get_array()
            assert 0.4 * len(F) * 3 < len(drawn) < 0.6 * len(F) * 3  # about half the faces, three vertices each
            assert np.all(sign * drawn > -0.05)
            (filled,) = [line for line in ax.lines if line.get_gid() == figures.GID_NEAR]
            (hollow,) = [line for line in ax.lines if line.get_gid() == figures.GID_FAR]
            assert len(filled.get_xdata()) == 1 and len(hollow.get_xdata()) == 1
            assert filled.get_markerfacecolor() != "none" and hollow.get_markerfacecolor() == "none"
    finally:
        plt.close(fig)

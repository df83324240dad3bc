"""Headless pictures and animations of the SPRBM (matplotlib Agg; Pillow for GIF, ffmpeg for MP4
when it is on the PATH)."""
from __future__ import annotations

import shutil

import numpy as np

from .kinematics import SPHERICAL

from . import drawing

VIEW = dict(elev=18, azim=-60)     # a fixed camera that shows the Bricard opening


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _cylinder(ax, a, b, r, color, n=12):
    d = b - a
    L = np.linalg.norm(d)
    if L < 1e-12:
        return
    z = d / L
    x = np.cross(z, [1, 0, 0]) if abs(z[0]) < 0.9 else np.cross(z, [0, 1, 0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    th = np.linspace(0, 2 * np.pi, n)
    s = np.array([0.0, 1.0])
    TH, S = np.meshgrid(th, s)
    P = a[:, None, None] + r * (np.cos(TH) * x[:, None, None] + np.sin(TH) * y[:, None, None]) + S * d[:, None, None]
    ax.plot_surface(P[0], P[1], P[2], color=color, linewidth=0, shade=True, alpha=0.95)


def draw(ax, model, q, title=None, labels=True):
    """Draw one configuration on a 3D axis; returns the joint points it drew (for tests)."""
    from .reference import base_body, legs
    colors = {base_body(model): "#888888"}
    bricard = {n for lg in legs(model) for n in (lg.spherical, lg.bricard)}
    corners, edges = drawing.bus_box(model, q)
    for i, j in edges:
        ax.plot(*np.array([corners[i], corners[j]]).T, color="#4060a0", lw=1.2)
    for name, a, b, r in drawing.link_cylinders(model, q):
        c = colors.get(name, "#d08030" if name in bricard else "#50a050")
        _cylinder(ax, a, b, r, c)
    pts = drawing.joint_points(model, q)
    P = np.array(list(pts.values()))
    ax.scatter(P[:, 0], P[:, 1], P[:, 2], color="k", s=8, depthshade=False)
    cuts = drawing.cut_points(model, q)
    for name, (pa, pb) in cuts.items():
        ax.scatter(*pa, color="red", s=25, depthshade=False)
        ax.scatter(*pb, color="red", s=25, marker="x", depthshade=False)
        if labels:
            ax.text(*(pa + [0, 0, 0.03]), name, color="red", fontsize=8)
    if labels:
        for s in (model.joint_names[i] for i in range(model.nb) if model.jtype[i] == SPHERICAL):
            ax.text(*(pts[s] + [0, 0, 0.03]), s, color="purple", fontsize=8)
    allp = np.vstack([corners, P] + [np.array([a, b]) for _, a, b, _ in drawing.link_cylinders(model, q)])
    c = 0.5 * (allp.max(0) + allp.min(0))
    half = 0.5 * (allp.max(0) - allp.min(0)).max() * 1.05
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)
    ax.set_box_aspect((1, 1, 1))                  # equal axis scales
    ax.view_init(**VIEW)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    if title:
        ax.set_title(title)
    return pts, cuts


def picture(model, states, out, titles=None):
    """One PNG with one panel per configuration (the Fig. 6 layout for the Table II states)."""
    plt = _mpl()
    fig = plt.figure(figsize=(4.2 * len(states), 4.4))
    for k, q in enumerate(states):
        ax = fig.add_subplot(1, len(states), k + 1, projection="3d")
        draw(ax, model, q, titles[k] if titles else None)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _frames(model, t, Q, idx, stage_end, dpi=70, target=None):
    """The GIF's frames at the rows idx of Q, each drawn once at the output's resolution
    (matplotlib's PillowWriter draws every frame twice) and quantized to 128 colours; target:
    animate's."""
    plt = _mpl()
    from PIL import Image
    fig = plt.figure(figsize=(4.8, 4.8), dpi=dpi)
    ax = fig.add_subplot(111, projection="3d")
    images = []
    for i in idx:
        for a in list(ax.collections) + list(ax.lines) + list(ax.texts):
            a.remove()          # the axes, their ticks and labels stay (ax.cla() rebuilt them: a third of a frame)
        _frame(ax, model, t[i], Q[i], stage_end, _target_row(target, i))
        fig.canvas.draw()
        images.append(Image.frombuffer("RGBA", fig.canvas.get_width_height(), fig.canvas.buffer_rgba())
                      .convert("RGB").quantize(colors=128))
    plt.close(fig)
    return images


def _target_row(target, i):
    return None if target is None else (target[0][i], target[1], target[2])


def _frame(ax, model, t, q, stage_end, target=None):
    draw(ax, model, q, labels=False)
    if target is not None:                      # (its state y, radius, half length)
        a, b = drawing.target_axis(target[0], target[2])
        _cylinder(ax, a, b, target[1], (0.85, 0.55, 0.2), n=16)
    stage = "tracking stage" if t <= stage_end else "stable stage"
    ax.text2D(0.02, 0.95, f"t = {t:5.2f} s  {stage}", transform=ax.transAxes, fontsize=9)


def animate(model, t, Q, out, stage_end=10.0, fps=10, max_frames=120, workers=1, target=None):
    """GIF (or MP4 when out ends in .mp4 and ffmpeg exists) of a run, time and stage in the corner.
    target: a capture's (Y (N, 13) its state at each row, radius, half length), drawn beside.
    workers > 1: the GIF's frames drawn by that many processes (this one and workers - 1 spawned:
    the caller's main module must be import-safe, as a console script's is; a pool that breaks
    leaves its frames to this process)."""
    plt = _mpl()
    idx = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    if str(out).endswith(".mp4") and shutil.which("ffmpeg"):
        from matplotlib import animation
        fig = plt.figure(figsize=(4.8, 4.8))
        ax = fig.add_subplot(111, projection="3d")

        def frame(k):
            ax.cla()
            _frame(ax, model, t[idx[k]], Q[idx[k]], stage_end, _target_row(target, idx[k]))
            return []
        anim = animation.FuncAnimation(fig, frame, frames=len(idx), blit=False)
        anim.save(out, writer=animation.FFMpegWriter(fps=fps), dpi=70)
        plt.close(fig)
        return out
    parts = [p for p in np.array_split(idx, max(1, int(workers))) if len(p)]
    if len(parts) == 1:
        images = _frames(model, t, Q, idx, stage_end, target=target)
    else:
        import concurrent.futures as cf
        import multiprocessing as mp
        with cf.ProcessPoolExecutor(len(parts) - 1, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_frames, model, t, Q, p, stage_end, target=target) for p in parts[1:]]
            images = _frames(model, t, Q, parts[0], stage_end, target=target)
            for p, f in zip(parts[1:], futures):
                try:
                    images += f.result()
                except cf.process.BrokenProcessPool:
                    images += _frames(model, t, Q, p, stage_end, target=target)
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return out

"""deployment.gif: the array unfolding in its plane, drawn from history.csv and
array.resolved.yaml of a ``simulate`` or ``size`` results folder.

Geometry (the model's Eq. 11): hinge 1 sits on the spacecraft side wall (the vertical
line x = 0) at the origin; body i's absolute angle is alpha_i = theta_1 + ... + theta_i,
so hinge i+1 = hinge i + l_i (cos alpha_i, sin alpha_i). Stowed, every body is parallel
to the wall (the panels overlap in this plane view); deployed, all alpha_i = 0.

Each CCL i runs along body i between a pulley of radius R_a,i at hinge i and one of
R_b,i at hinge i+1; its two strands are drawn beside the body, the one carrying
T0_i + dF_i on the left of the body's direction and T0_i - dF_i on the right, coloured by
tension (one colour scale for the whole film). A strand is slack when T0_i - |dF_i| <= 0:
that strand is drawn dashed grey.

Frames: about :data:`FRAMES` frames sampled uniformly in time (their duration rounded to
the GIF's whole centiseconds), played at the study's time scale (real time), unless that
needs frames shorter than :data:`MIN_FRAME_MS` (a short
deployment is then slowed down, and the film says by how much). Drawn with matplotlib
(the static axes once, the moving artists blitted per frame: 80 frames in about a second)
and written by pillow; a film over :data:`MAX_BYTES` is redrawn with fewer frames.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

FRAMES = 80
MIN_FRAME_MS = 40
MAX_BYTES = 2_000_000
GIF_FILE = "deployment.gif"


def body_points(theta_rad: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Hinge positions (n+1, 2) for one instant: hinge 1 at the origin, the tip last."""
    alpha = np.cumsum(np.asarray(theta_rad, dtype=float))  # Eq. 11
    steps = np.asarray(lengths, dtype=float)[:, None] * np.c_[np.cos(alpha), np.sin(alpha)]
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def strand_tensions(dF: np.ndarray, T0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tension of the left strand T0 + dF, of the right strand T0 - dF, slack mask of
    each pair (2, m)): a strand is slack when T0 - |dF| <= 0, and then it is the one
    whose tension would be <= 0."""
    dF, T0 = np.asarray(dF, dtype=float), np.asarray(T0, dtype=float)
    left, right = T0 + dF, T0 - dF
    return left, right, np.vstack([left <= 0, right <= 0])


def _strands(p0: np.ndarray, p1: np.ndarray, ra: float, rb: float) -> tuple[np.ndarray, np.ndarray]:
    """The two strands of a CCL between pulleys at p0 (radius ra) and p1 (radius rb):
    outer tangent segments, approximated by offsets along the body's normal."""
    d = p1 - p0
    L = float(np.hypot(*d)) or 1.0
    nrm = np.array([-d[1], d[0]]) / L
    return np.array([p0 + ra * nrm, p1 + rb * nrm]), np.array([p0 - ra * nrm, p1 - rb * nrm])


def draw_deployment(history: pd.DataFrame, array: dict, path: Path, title: str = "", frames: int = FRAMES,
                    dpi: int = 80) -> Path:
    """Write the GIF of one deployment; returns its path (see the module docstring)."""
    from matplotlib import cm, colormaps, colors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    n = int(array["n"])
    lengths = np.array([b["length_m"] for b in array["bodies"]], dtype=float)
    ra = np.array([c["radius_a_m"] for c in array["ccls"]], dtype=float)
    rb = np.array([c["radius_b_m"] for c in array["ccls"]], dtype=float)
    T0 = np.array([c["pretension_N"] for c in array["ccls"]], dtype=float)
    m = n - 1
    t = history["t_s"].to_numpy(dtype=float)
    th = np.column_stack([history[f"theta{i + 1}_deg"].to_numpy(dtype=float) for i in range(n)]) * math.pi / 180
    dF = np.column_stack([history[f"dF_ccl{i + 1}_N"].to_numpy(dtype=float) for i in range(m)]) if m else np.zeros((len(t), 0))
    span = float(t[-1] - t[0]) or 1.0
    play_ms = 1000.0 * span / max(frames - 1, 1)  # one frame's share at real time
    if play_ms < MIN_FRAME_MS:
        slow, frame_ms = MIN_FRAME_MS / play_ms, float(MIN_FRAME_MS)
    else:  # GIF durations are whole centiseconds: round, and fit the frame count to it
        slow, frame_ms = 1.0, 10.0 * max(1, round(play_ms / 10.0))
    step = frame_ms / 1000.0 / slow  # simulated seconds per frame
    K = int(math.ceil(span / step - 1e-9)) + 1
    tf = np.minimum(t[0] + step * np.arange(K), t[-1])
    idx = np.clip(np.searchsorted(t, tf), 0, len(t) - 1)
    Tmax = float(np.max(T0[None, :] + np.abs(dF))) if m else 1.0
    norm = colors.Normalize(0.0, max(Tmax, 1e-9))
    cmap = colormaps["plasma"]
    reach = float(lengths.sum())

    fig = Figure(figsize=(6.4, 4.8), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0.1, 0.11, 0.74, 0.78])
    cax = fig.add_axes([0.87, 0.15, 0.03, 0.66])
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax, label="strand tension (N)")
    wall = -0.03 * reach
    ax.set_xlim(wall - 0.08 * reach, 1.05 * reach)
    ax.set_ylim(-0.5 * reach, 0.5 * reach)
    ax.set_aspect("equal")
    ax.axvline(wall, color="0.35", lw=4)  # the spacecraft side wall
    ax.set_xlabel("x (m), away from the side wall")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    # pulleys and strands drawn EXAG times their size, else they vanish in the body's line
    exag = max(1.0, 0.03 * reach / max(float(np.max(np.r_[ra, rb])) if m else 1.0, 1e-9))
    ax.set_title((title + "\n" if title else "") + (f"pulleys and strands drawn {exag:.2g}x their size; "
                 "dashed grey: slack strand" if m else ""), fontsize=8)
    kw = dict(animated=True)
    bodies = [ax.plot([], [], "-", color="C2" if i == 0 else "C0", lw=3.5, solid_capstyle="round", **kw)[0]
              for i in range(n)]
    hinges = ax.plot([], [], "o", color="k", ms=4, **kw)[0]
    pulleys = [(ax.add_patch(Circle((0, 0), exag * ra[i], fill=False, lw=0.8, color="0.2", **kw)),
                ax.add_patch(Circle((0, 0), exag * rb[i], fill=False, lw=0.8, color="0.2", **kw))) for i in range(m)]
    strands = [(ax.plot([], [], lw=1.6, **kw)[0], ax.plot([], [], lw=1.6, **kw)[0]) for _ in range(m)]
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9, **kw)
    pace = "real time" if slow == 1.0 else f"slowed {slow:.3g}x"
    dynamic = bodies + [hinges] + [p for pair in pulleys for p in pair] + [s for pair in strands for s in pair] + [clock]

    def update(k):
        j = idx[k]
        P = body_points(th[j], lengths)
        for i, ln in enumerate(bodies):
            ln.set_data(P[i:i + 2, 0], P[i:i + 2, 1])
        hinges.set_data(P[:-1, 0], P[:-1, 1])
        n_slack = 0
        if m:
            left, right, slack = strand_tensions(dF[j], T0)
            n_slack = int(slack.sum())
        for i in range(m):
            pulleys[i][0].center = tuple(P[i])
            pulleys[i][1].center = tuple(P[i + 1])
            sl, sr = _strands(P[i], P[i + 1], exag * ra[i], exag * rb[i])
            for s, (line, seg, T) in enumerate(((strands[i][0], sl, left[i]), (strands[i][1], sr, right[i]))):
                line.set_data(seg[:, 0], seg[:, 1])
                if slack[s, i]:
                    line.set_color("0.6")
                    line.set_linestyle("--")
                else:
                    line.set_color(cmap(norm(T)))
                    line.set_linestyle("-")
        clock.set_text(f"t = {t[j]:.2f} s of {t[-1]:.2f} s ({pace})" + (f", {n_slack} slack" if n_slack else ""))

    from PIL import Image

    canvas.draw()  # the static part once; each frame blits the moving artists on it
    background = canvas.copy_from_bbox(fig.bbox)
    images, palette = [], None
    for k in range(len(tf)):
        canvas.restore_region(background)
        update(k)
        for art in dynamic:
            ax.draw_artist(art)
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
        if palette is None:  # one palette for the film (the colour bar holds every tension colour)
            palette = rgb.quantize(colors=96, method=Image.Quantize.MEDIANCUT)
        images.append(rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".gif", dir=path.parent)
    os.close(fd)
    try:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(frame_ms),
                       loop=0, optimize=False)
        if os.path.getsize(tmp) > MAX_BYTES and frames > 30:
            os.unlink(tmp)
            return draw_deployment(history, array, path, title, frames=frames * 2 // 3, dpi=dpi)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def deployment_gif(folder: Path, title: str = "") -> list[str]:
    """deployment.gif of a results folder with history.csv and array.resolved.yaml
    (nothing when either is missing); the names of the files written."""
    folder = Path(folder)
    hist, arr = folder / "history.csv", folder / "array.resolved.yaml"
    if not hist.is_file() or not arr.is_file():
        return []
    h = pd.read_csv(hist)
    if len(h) < 2:
        return []
    array = yaml.safe_load(arr.read_text(encoding="utf-8"))["array"]
    draw_deployment(h, array, folder / GIF_FILE, title)
    return [GIF_FILE]

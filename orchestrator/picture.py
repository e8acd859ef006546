"""Pictures of a pick for people: the frame, the target mask, the grasps, the outcome."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from scgrasp.types import Camera, Grasp


def project(camera: Camera, points_world: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates of (N, 3) world points (OpenCV camera, pixel centres)."""
    w2c = np.linalg.inv(camera.camera_to_world)
    p = points_world @ w2c[:3, :3].T + w2c[:3, 3]
    k = camera.intrinsics
    z = np.maximum(p[:, 2], 1e-6)
    return np.stack([k.fx * p[:, 0] / z + k.cx - 0.5, k.fy * p[:, 1] / z + k.cy - 0.5], 1)


def draw_grasp(ax, camera: Camera, g: Grasp, color, label: str | None = None) -> None:
    """A grasp as seen from the camera: the two pads, the approach line and the TCP."""
    x, z, t = g.pose[:3, 0], g.pose[:3, 2], g.pose[:3, 3]
    half = max(g.width, 0.01) / 2
    pts = np.array(
        [t + half * x, t - half * x, t - 0.08 * z, t + half * x - 0.04 * z, t - half * x - 0.04 * z]
    )
    uv = project(camera, pts)
    ax.plot(uv[[3, 0], 0], uv[[3, 0], 1], color=color, lw=2)
    ax.plot(uv[[4, 1], 0], uv[[4, 1], 1], color=color, lw=2)
    ax.plot(uv[[3, 4], 0], uv[[3, 4], 1], color=color, lw=2)
    mid = (pts[3] + pts[4]) / 2
    uvm = project(camera, np.array([mid, pts[2]]))
    ax.plot(uvm[:, 0], uvm[:, 1], color=color, lw=1.5)
    if label:
        ax.text(uv[0, 0] + 4, uv[0, 1], label, color=color, fontsize=8, weight="bold")


def pick_figure(
    out: Path,
    *,
    title: str,
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray | None,
    camera: Camera,
    grasps: list[Grasp],
    executed: int,
    outcome_lines: list[str],
    after_rgb: np.ndarray | None = None,
    completed_vertices: np.ndarray | None = None,
    partial_points: np.ndarray | None = None,
) -> Path:
    """Write a 2x2 PNG: frame + mask, the completed shape over the frame (or the depth when
    there is none), ranked grasps, the scene after the pick."""
    plt.switch_backend("Agg")
    fig, axes = plt.subplots(2, 2, figsize=(12, 9.4))
    ax = axes[0, 0]
    ax.imshow(rgb)
    if mask is not None and mask.any():
        overlay = np.zeros((*mask.shape, 4))
        overlay[mask] = (0.0, 1.0, 0.3, 0.45)
        ax.imshow(overlay)
        ax.contour(mask, levels=[0.5], colors="lime", linewidths=1.2)
    ax.set_title("RGB frame and target mask")
    ax = axes[0, 1]
    if completed_vertices is not None and len(completed_vertices):
        ax.imshow(rgb, alpha=0.45)
        uv = project(camera, completed_vertices)
        ax.scatter(uv[:, 0], uv[:, 1], s=2, c="deepskyblue", alpha=0.5, label="completed")
        if partial_points is not None and len(partial_points):
            uvp = project(camera, partial_points)
            ax.scatter(uvp[:, 0], uvp[:, 1], s=2, c="red", alpha=0.6, label="observed")
        ax.set_xlim(0, rgb.shape[1])
        ax.set_ylim(rgb.shape[0], 0)
        ax.legend(loc="upper right", markerscale=4, fontsize=8)
        ax.set_title("completed shape (blue) over the observed points (red)")
    else:
        im = ax.imshow(np.where(np.isfinite(depth), depth, np.nan), cmap="viridis")
        fig.colorbar(im, ax=ax, fraction=0.035, label="depth (m)")
        ax.set_title(f"depth ({np.isnan(depth).mean() * 100:.1f}% missing)")
    ax = axes[1, 0]
    ax.imshow(rgb)
    colors = plt.cm.autumn(np.linspace(0, 0.8, max(len(grasps), 1)))
    for i, g in reversed(list(enumerate(grasps))):
        c = "cyan" if i == executed else colors[i]
        draw_grasp(ax, camera, g, c, f"{i + 1}:{g.score:.2f}")
    ax.set_title("ranked grasps (cyan: executed)")
    ax = axes[1, 1]
    if after_rgb is not None:
        ax.imshow(after_rgb)
        ax.set_title("after the pick")
    # the outcome under the panels, across the figure (long timing lines wrap)
    lines = [w for line in outcome_lines for w in textwrap.wrap(line, 130) or [""]]
    fig.text(
        0.5,
        0.012,
        "\n".join(lines),
        ha="center",
        va="bottom",
        multialignment="left",
        fontsize=9,
        family="monospace",
        bbox=dict(facecolor="whitesmoke", edgecolor="grey", boxstyle="round,pad=0.4"),
    )
    if mask is not None and mask.any():  # zoom the shape and grasp panels on the target
        v, u = np.nonzero(mask)
        cu, cv = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
        half = max(u.max() - u.min(), v.max() - v.min(), 60) * 1.6
        for a in (axes[0, 1], axes[1, 0]):
            a.set_xlim(cu - half, cu + half)
            a.set_ylim(cv + half * 0.75, cv - half * 0.75)
    for a in axes.ravel():
        a.set_axis_off()
    fig.suptitle(title, fontsize=12)
    fig.tight_layout(rect=(0.0, 0.025 + 0.022 * len(lines), 1.0, 0.97))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out

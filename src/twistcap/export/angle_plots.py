"""Joint angle curves over time, both sides on one axis, each with its 1-sigma band:
``plots/angles_lower.png`` (pelvis, hips, knees, ankles) and ``plots/angles_upper.png`` (trunk,
neck, shoulders, elbows, wrists)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import Anatomy

Array = NDArray[np.float64]

LOWER = ("pelvis", "hip", "knee", "ankle")
SIDES = {"_l": ("left", "tab:blue"), "_r": ("right", "tab:red"), "": ("", "black")}


def _panels(anatomy: Anatomy) -> dict[str, list[tuple[int, str]]]:
    """Angle names without the side -> (column, side suffix), in column order; no
    translations."""
    panels: dict[str, list[tuple[int, str]]] = {}
    for i, (name, unit) in enumerate(zip(anatomy.names, anatomy.units, strict=True)):
        if unit != "deg":
            continue
        side = name[-2:] if name.endswith(("_l", "_r")) else ""
        panels.setdefault(name[: len(name) - len(side)], []).append((i, side))
    return panels


def _draw(ax, times_s: Array, values: Array, sigma: Array, curves: list[tuple[int, str]]) -> None:
    lo, hi = np.inf, -np.inf
    for col, side in curves:
        label, colour = SIDES[side]
        v, s = values[:, col], sigma[:, col]
        ax.fill_between(times_s, v - s, v + s, color=colour, alpha=0.2, lw=0)
        ax.plot(times_s, v, color=colour, lw=1.0, label=label or None)
        lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    pad = max(5.0, 0.15 * (hi - lo))
    ax.set_ylim(lo - pad, hi + pad)  # a capped (undetermined) sigma does not flatten the curve
    ax.grid(True, alpha=0.3)


def plot_angles(
    out_dir: Path, anatomy: Anatomy, times_s: Array, values: Array, sigma: Array, title: str = ""
) -> list[Path]:
    """The two figures in ``out_dir`` from ``values`` and ``sigma`` ``(N, A)``."""
    panels = _panels(anatomy)
    paths = []
    for part, keep in (("lower", True), ("upper", False)):
        names = [n for n in panels if n.startswith(LOWER) == keep]
        if not names:
            continue
        cols = 3
        rows = -(-len(names) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(12, 2.3 * rows), squeeze=False,
                                 sharex=True)  # fmt: skip
        for ax, name in zip(axes.flat, names, strict=False):
            _draw(ax, times_s, values, sigma, panels[name])
            ax.set_title(f"{name.replace('_', ' ')} [deg]", fontsize=9)
        for ax in list(axes.flat)[len(names) :]:
            ax.axis("off")
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        handles = [plt.Line2D([], [], color=c, label=lbl) for lbl, c in SIDES.values() if lbl]
        fig.legend(handles=handles, loc="upper right", fontsize=8,
                   title="band: 1 sigma", title_fontsize=8)  # fmt: skip
        fig.suptitle(f"{title} joint angles ({part} body)".strip(), fontsize=11)
        fig.tight_layout(rect=(0, 0, 0.93, 0.97))
        path = out_dir / f"angles_{part}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths

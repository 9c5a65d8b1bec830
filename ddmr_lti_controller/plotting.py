"""
Figures: the paper's Fig. 3 (pose against time, cost against iteration) and x-y paths.

Matplotlib is imported lazily with the non-interactive Agg backend, so the core
never needs a display.
"""
from __future__ import annotations

import numpy as np

from .rollout import Problem, simulate


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_synthesis(problem: Problem, K, cost_history, filename: str, title: str = "",
                   history_label: str = "iteration") -> None:
    """
    Plot Fig. 3 of the paper for gain ``K``.

    (a) x, y, theta of robot and reference against time, (b) J against
    iteration (when ``cost_history`` is given), and (c) the x-y path.
    """
    plt = _pyplot()
    ro = simulate(problem, K)
    q, ref, t = ro.states[0], problem.reference, problem.times
    ncols = 3 if cost_history else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.0 * ncols, 4.2))
    ax = axes[0]
    for i, (label, color) in enumerate((("x [m]", "C0"), ("y [m]", "C1"), ("theta [rad]", "C2"))):
        ax.plot(t, ref[:, i], "-", color=color, label=f"desired {label}")
        ax.plot(t, q[:, i], ":", color=color, lw=2, label=f"robot {label}")
    ax.set_xlabel("t [s]")
    ax.set_title("(a) pose against time")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    col = 1
    if cost_history:
        ax = axes[col]
        ax.semilogy(np.arange(len(cost_history)), cost_history, "k-")
        ax.set_xlabel(history_label)
        ax.set_ylabel("J(K)")
        ax.set_title("(b) cost against iteration")
        ax.grid(alpha=0.3, which="both")
        col += 1
    _draw_paths(axes[col], ref, {"robot": q})
    axes[col].set_title("x-y path")
    _save(plt, fig, filename, title, suptitle=True)


_STYLES = ["--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1))]


def _draw_paths(ax, reference: np.ndarray, paths: dict) -> None:
    """Draw the reference and labelled paths on equal x-y axes [m]; a dot marks each start."""
    ax.plot(reference[:, 0], reference[:, 1], "k-", lw=2, label="desired")
    for i, (label, path) in enumerate(paths.items()):
        path = np.asarray(path)
        line, = ax.plot(path[:, 0], path[:, 1], linestyle=_STYLES[i % len(_STYLES)], lw=1.6,
                        label=label)
        ax.plot(path[0, 0], path[0, 1], "o", color=line.get_color(), ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _save(plt, fig, filename: str, title: str, suptitle: bool = False) -> None:
    if title:
        if suptitle:
            fig.suptitle(title, fontsize=10)
        else:
            fig.axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
    plt.close(fig)


def plot_paths(reference: np.ndarray, paths: dict, filename: str, title: str = "") -> None:
    """x-y plot of a reference (N, 2+) and several labelled paths (each (N, 2+))."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    _draw_paths(ax, reference, paths)
    _save(plt, fig, filename, title)

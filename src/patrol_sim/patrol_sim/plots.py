"""Plots: box plots of a metric per policy (the style of the paper's Fig. 4-6) and map drawings."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from patrol_sim.maps import PatrolMap  # noqa: E402


def tick_label(label: str, width: int = 24) -> str:
    """A policy label in lines that fit under its box: one line per robot of a team (`;`), and
    lines longer than `width` broken after a parameter's comma."""
    lines = []
    parts = label.split(";")
    for i, part in enumerate(parts):
        pieces = part.split(",")
        line = pieces[0]
        for piece in pieces[1:]:
            if line and len(line) + 1 + len(piece) > width:
                lines.append(line + ",")
                line = piece
            else:
                line = f"{line},{piece}"
        lines.append(line + (";" if i < len(parts) - 1 else ""))
    return "\n".join(lines)


def metric_boxplot(values: dict[str, list[float]], title: str, ylabel: str, path: str,
                   reference: dict[str, float] | None = None) -> None:
    labels = [tick_label(k) for k in values]
    lines = max(label.count("\n") + 1 for label in labels)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(labels) + 1.5), 4.0 + 0.15 * lines))
    ax.boxplot(list(values.values()), widths=0.5, showmeans=True,
               meanprops={"marker": "^", "markerfacecolor": "white", "markeredgecolor": "black"})
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8 if lines > 1 else None,
                  rotation=20 if len(labels) > 4 and lines == 1 else 0)
    for name, y in (reference or {}).items():
        ax.axhline(y, linestyle="--", color="tab:gray", linewidth=1)
        ax.text(0.55, y, f" {name}", va="bottom", fontsize=8, color="tab:gray")
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)


def draw_map(m: PatrolMap, path: str) -> None:
    """Nodes with ids (patrol nodes as circles, waypoints as small squares), corridor edges with
    their lengths."""
    xs = [n.xy[0] for n in m.nodes.values()]
    ys = [n.xy[1] for n in m.nodes.values()]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    fig, ax = plt.subplots(figsize=(7, 7 * max(0.4, (max(ys) - min(ys) + 1) / (max(xs) - min(xs) + 1))))
    for u, v, w in m.edges:
        (x0, y0), (x1, y1) = m.nodes[u].xy, m.nodes[v].xy
        ax.plot([x0, x1], [y0, y1], color="0.6", linewidth=1.5, zorder=1)
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, str(w), fontsize=7, color="tab:blue",
                ha="center", va="center", bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none"},
                zorder=2)
    patrol = [n for n in m.nodes.values() if n.patrol]
    way = [n for n in m.nodes.values() if not n.patrol]
    ax.scatter([n.xy[0] for n in patrol], [n.xy[1] for n in patrol], s=260, c="tab:orange",
               edgecolors="black", zorder=3, label="patrol node")
    if way:
        ax.scatter([n.xy[0] for n in way], [n.xy[1] for n in way], s=60, marker="s", c="0.85",
                   edgecolors="black", zorder=3, label="waypoint")
    for n in m.nodes.values():
        ax.text(n.xy[0], n.xy[1], str(n.id), fontsize=7 if n.patrol else 6, ha="center",
                va="center", zorder=4)
    ax.set_title(f"{m.name}: {m.num_patrol} patrol nodes, {len(m.nodes) - m.num_patrol} waypoints, "
                 f"{m.num_action_edges} action edges")
    ax.set_aspect("equal")
    ax.margins(0.05 * span / max(span, 1.0) + 0.05)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)

"""Whether gat_mat's frontier lies above a baseline's (issue 24's frontier target).

Both frontiers are points (AGI, H_G), one per temperature. The target: at every baseline point
whose AGI falls inside gat_mat's AGI range [lowest, highest] (inclusive), gat_mat's H_G at that
AGI is at least the baseline's; and the baseline reaches no AGI below gat_mat's lowest.

gat_mat's H_G at an AGI is read off the piecewise-linear curve through its points sorted by
AGI (points of equal AGI: the highest H_G of them). A non-monotone frontier is taken as it is:
where H_G dips between two temperatures, the dip counts against gat_mat, even if a point of
lower AGI has a higher H_G. That is the stricter reading (the upper envelope would credit
gat_mat with any H_G it reaches at a lower AGI).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PointVerdict:
    temperature: float
    agi: float
    entropy: float
    inside: bool            # its AGI lies inside gat_mat's AGI range
    gat_entropy: float | None  # gat_mat's interpolated H_G at that AGI (None: outside)
    margin: float | None    # gat_entropy - entropy (None: outside)
    below_range: bool       # its AGI is below gat_mat's lowest


@dataclass(frozen=True)
class FrontierComparison:
    points: list[PointVerdict]
    gat_agi_range: tuple[float, float]
    holds: bool             # every inside margin >= 0 and no point below the range

    def record(self) -> dict:
        return {"gat_agi_range": list(self.gat_agi_range), "holds": self.holds,
                "points": [asdict(p) for p in self.points]}


def interpolate_entropy(curve: list[tuple[float, float]], agi: float) -> float | None:
    """H_G of the piecewise-linear curve through (AGI, H_G) points sorted by AGI (equal AGI:
    the highest H_G) at `agi`; None outside the curve's AGI range."""
    best: dict[float, float] = {}
    for x, y in curve:
        best[x] = max(y, best.get(x, y))
    xs = sorted(best)
    if not xs or agi < xs[0] or agi > xs[-1]:
        return None
    for x0, x1 in zip(xs, xs[1:]):
        if x0 <= agi <= x1:
            y0, y1 = best[x0], best[x1]
            return y0 + (y1 - y0) * (agi - x0) / (x1 - x0)
    return best[xs[0]]  # a single AGI value: the curve is one point


def compare_frontiers(gat: list[tuple[float, float]],
                      baseline: list[tuple[float, float, float]]) -> FrontierComparison:
    """gat: (AGI, H_G) per gat_mat temperature; baseline: (temperature, AGI, H_G) per point."""
    if not gat:
        raise ValueError("gat_mat's frontier has no points")
    lo, hi = min(x for x, _ in gat), max(x for x, _ in gat)
    points = []
    for t, agi, hg in baseline:
        g = interpolate_entropy(gat, agi)
        points.append(PointVerdict(t, agi, hg, g is not None, g,
                                   None if g is None else g - hg, agi < lo))
    holds = all(p.margin >= 0 for p in points if p.inside) and not any(p.below_range for p in points)
    return FrontierComparison(points, (lo, hi), holds)


def comparison_markdown(c: FrontierComparison, name: str = "softmax") -> str:
    """The comparison as a table and a one-line verdict."""
    lines = [f"gat_mat's AGI range {c.gat_agi_range[0]:.2f} .. {c.gat_agi_range[1]:.2f}; "
             f"gat_mat's H_G interpolated linearly in AGI through its points sorted by AGI.\n",
             f"| {name} temperature | AGI | H_G | inside gat_mat's AGI range | gat_mat H_G there "
             "| margin (gat_mat − " + name + ") |",
             "|---|---|---|---|---|---|"]
    for p in c.points:
        where = "yes" if p.inside else ("below (fails)" if p.below_range else "above")
        gat = "" if p.gat_entropy is None else f"{p.gat_entropy:.2f}"
        margin = "" if p.margin is None else f"{p.margin:+.2f}"
        lines.append(f"| {p.temperature:g} | {p.agi:.2f} | {p.entropy:.2f} | {where} | {gat} | {margin} |")
    verdict = ("holds: gat_mat's frontier lies above " + name + "'s" if c.holds else
               "fails: gat_mat's frontier does not lie above " + name + "'s everywhere")
    return "\n".join(lines) + f"\n\nverdict: {verdict}\n"

"""The loop-corridor probe's table: per map, the default's and the fine-tuned model's mean AGI
over greedy's (paired by seed, ± standard error) and H_G − greedy's. Run in this folder after
command.txt; prints markdown."""

import json
import statistics
from pathlib import Path


def runs(folder: Path) -> dict[str, dict[int, tuple[float, float]]]:
    out: dict[str, dict[int, tuple[float, float]]] = {}
    for line in (folder / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        params = ",".join(f"{k}={v}" for k, v in r["params"].items()
                          if k in ("model", "temperature") and v not in ("", 0.0))
        label = r["policy"] + (f":{params}" if params else "")
        out.setdefault(label, {})[r["seed"]] = (r["agi"], r["entropy"])
    return out


def cell(mine: dict, greedy: dict) -> str:
    ratios = [mine[s][0] / greedy[s][0] for s in greedy]
    dh = statistics.fmean(mine[s][1] - greedy[s][1] for s in greedy)
    se = statistics.stdev(ratios) / len(ratios) ** 0.5
    return f"{statistics.fmean(ratios):.3f} ± {se:.3f}, {dh:+.2f}"


def main() -> None:
    print("| case | policy | AGI / greedy's (paired) ± s.e., H_G − greedy's |\n|---|---|---|")
    for folder in sorted(Path("eval").iterdir()):
        by = runs(folder)
        greedy = by.pop("greedy")
        for label, mine in by.items():
            print(f"| {folder.name} | {label} | {cell(mine, greedy)} |")


if __name__ == "__main__":
    main()

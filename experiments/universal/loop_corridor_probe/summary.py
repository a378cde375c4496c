"""The loop-corridor probe's table: per map, each policy's mean AGI over greedy's (paired by
seed, ± standard error) and H_G − greedy's, as zero_shot.py's tables give them. Run in this
folder after command.txt; prints markdown."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from zero_shot import hg_margin, paired_ratio  # noqa: E402


def runs(folder: Path) -> dict[str, dict[int, tuple[float, float]]]:
    """{policy label: {seed: (AGI, H_G)}} of one `patrol eval --out` folder."""
    out: dict[str, dict[int, tuple[float, float]]] = {}
    for line in (folder / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        params = ",".join(f"{k}={v}" for k, v in r["params"].items()
                          if k in ("model", "temperature") and v not in ("", 0.0))
        label = r["policy"] + (f":{params}" if params else "")
        out.setdefault(label, {})[r["seed"]] = (r["agi"], r["entropy"])
    return out


def cell(mine: dict, greedy: dict) -> str:
    ratio, se = paired_ratio(mine, greedy)
    return f"{ratio:.3f} ± {se:.3f}, {hg_margin(mine, greedy):+.2f}"


def main() -> None:
    print("| case | policy | AGI / greedy's (paired) ± s.e., H_G − greedy's |\n|---|---|---|")
    for folder in sorted(Path("eval").iterdir()):
        by = runs(folder)
        greedy = by.pop("greedy")
        for label, mine in by.items():
            print(f"| {folder.name} | {label} | {cell(mine, greedy)} |")


if __name__ == "__main__":
    main()

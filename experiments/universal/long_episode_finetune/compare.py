"""The long-episode fine-tuning's validation, case by case (comparison.md): each setting's AGI
ratio to greedy's and H_G margin over greedy's on the 45 cases (zero_shot.py's rule-table
cells), with the count that meets the zero-shot target and the mean AGI ratio. Run here:

    python compare.py > comparison.md
"""
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from zero_shot import comparison_cell, meets, paired_means, read_runs  # noqa: E402

SETTINGS = {"default": "default45.jsonl", "L, A (T = 0.1; 4 below R = 23.875)": "L_A.jsonl",
            "L, B (T = 0.5; 4 below)": "L_B.jsonl", "L, C (T = 2; 8 below)": "L_C.jsonl"}

_, greedy = read_runs("greedy45.jsonl")
runs = {name: read_runs(path)[1] for name, path in SETTINGS.items()}
cases = list(runs["L, A (T = 0.1; 4 below R = 23.875)"])  # the order the set runs them in
met = {name: {c for c in cases if meets(by_case[c], greedy[c])} for name, by_case in runs.items()}


def mean_ratio(by_case) -> float:
    return statistics.fmean(agi / agi_base for agi, _, agi_base, _ in
                            (paired_means(by_case[c], greedy[c]) for c in cases))


print("AGI / greedy's and H_G − greedy's (nats), 10 runs, seeds 60000+, T = 3000 "
      "(validation-real: 5000); ✓ meets the target\n")
print("| case | " + " | ".join(SETTINGS) + " |\n|---|" + "---|" * len(SETTINGS))
for case in cases:
    print(f"| {case} | " + " | ".join(comparison_cell(runs[n][case], greedy[case], case in met[n])
                                     for n in SETTINGS) + " |")
print("| **met, of 45** | " + " | ".join(f"**{len(met[n])}**" for n in SETTINGS) + " |")
print("| mean AGI ratio | " + " | ".join(f"{mean_ratio(runs[n]):.4f}" for n in SETTINGS) + " |")

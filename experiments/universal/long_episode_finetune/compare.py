"""The long-episode fine-tuning's validation, case by case (comparison.md): each setting's AGI
ratio to greedy's and H_G margin over greedy's on the 45 cases, with the count that meets the
zero-shot target (AGI <= 1.03 x greedy's, more H_G) and the mean AGI ratio. Run here."""
import collections
import json


def load(path):
    runs = collections.defaultdict(list)
    for row in map(json.loads, open(path)):
        runs[row["case"]].append((row["agi"], row["entropy"]))
    return runs


def mean(values, i):
    return sum(v[i] for v in values) / len(values)


greedy = load("greedy45.jsonl")
settings = {"default": load("default45.jsonl"), "L, A (T = 0.1; 4 below R = 23.875)": load("L_A.jsonl"),
            "L, B (T = 0.5; 4 below)": load("L_B.jsonl"), "L, C (T = 2; 8 below)": load("L_C.jsonl")}
cases = list(dict.fromkeys(json.loads(line)["case"] for line in open("L_A.jsonl")))
met, ratios = collections.Counter(), collections.defaultdict(list)


def cell(name, case):
    agi, hg = mean(settings[name][case], 0), mean(settings[name][case], 1)
    ratio, margin = agi / mean(greedy[case], 0), hg - mean(greedy[case], 1)
    ok = ratio <= 1.03 and margin > 0
    met[name] += ok
    ratios[name].append(ratio)
    return f"{ratio:.3f}, {margin:+.2f}{' ✓' if ok else ''}"


print("AGI / greedy's and H_G − greedy's (nats), 10 runs, seeds 60000+, T = 3000 "
      "(validation-real: 5000); ✓ meets the target\n")
print("| case | " + " | ".join(settings) + " |\n|---|" + "---|" * len(settings))
for case in cases:
    print(f"| {case} | " + " | ".join(cell(name, case) for name in settings) + " |")
print("| **met, of 45** | " + " | ".join(f"**{met[name]}**" for name in settings) + " |")
print("| mean AGI ratio | " + " | ".join(f"{sum(ratios[n]) / len(ratios[n]):.4f}" for n in settings) + " |")

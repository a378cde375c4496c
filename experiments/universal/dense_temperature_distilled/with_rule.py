"""Write a model file (.pt or .npz) with a dense-team default temperature: the weights and the
other metadata of --model, unchanged, and `temperature_below` set to the given [R, T] pairs
(what `patrol train --default-temperature-below` stores), so that gat_mat runs at T on teams
whose ideal revisit interval is below R. Trains nothing.

    python experiments/universal/dense_temperature_distilled/with_rule.py --model universal \
        --below 23.875:4 --out universal_dense.npz
"""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from patrol_sim.cli import CLIError, Parser, run_reporting

from patrol_policy.commands import _revisit_temperature, _write_model
from patrol_policy.plugin import bundled_model_named, load_cached, temperatures_below

# this script as the repository names it, for the command the model file records
RELATIVE = Path(__file__).resolve().relative_to(Path(__file__).resolve().parents[3]).as_posix()


def main(argv=None) -> int:
    parser = Parser(prog="with_rule.py", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="bundled model name or model file")
    parser.add_argument("--below", required=True, type=_revisit_temperature, action="append",
                        metavar="R:T", help="a default temperature T below R (repeatable)")
    parser.add_argument("--out", required=True, type=Path, help="the file to write (.pt, .npz)")
    args = parser.parse_args(argv)

    def go():
        source = Path(args.model)
        if not source.is_file():
            source = bundled_model_named(args.model)
        if args.out.suffix not in (".pt", ".npz") or (
                source.suffix == ".npz" and args.out.suffix == ".pt"):
            raise CLIError(f"--out {args.out}: write a .npz, or a .pt from a .pt model")
        _, meta = load_cached(source)
        # the file's record of how it was made goes on with this step, as a resumed
        # `patrol train` adds its command
        step = "python " + " ".join(shlex.quote(a) for a in [RELATIVE, *(argv or sys.argv[1:])])
        meta = dict(meta, temperature_below=[list(p) for p in sorted(args.below)],
                    command=f"{meta['command']} ; {step}" if meta.get("command") else step)
        temperatures_below(meta)  # refuses what gat_mat would refuse, before writing
        _write_model(source, args.out, meta)
        print(f"wrote {args.out}: {source.name} with temperature_below {meta['temperature_below']}")
        return 0

    return run_reporting(go, "with_rule.py")


if __name__ == "__main__":
    sys.exit(main())

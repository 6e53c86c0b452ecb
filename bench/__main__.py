"""STAF's benchmarks as one tool; run from the repository root.

    python -m bench latency     the network step alone, per model: ms, parameters, GFLOPs
    python -m bench e2e         staf-track's pipeline per model, split into its stages
    python -m bench decoder     decoder + tracker against the number of people (oracle fields)
    python -m bench framerate   tracking accuracy against frame rate: STAF and two baselines
    python -m bench heldout     tracking on eleven held-out scenes, per model
    python -m bench memory      peak memory of a long run, and whether it grows
    python -m bench live        latency and dropped frames on a served live stream (ffmpeg)
    python -m bench engines     speed of each model x engine x precision (what `auto` ranks)
    python -m bench precision   accuracy of each model x engine x precision against fp32
    python -m bench labelled    COCO keypoint AP against human labels, peers in the same run
    python -m bench peers       STAF against other pose trackers (bench/peers/)
    python -m bench stride      --stride 1-4: accuracy against speed, every frame written
    python -m bench scale_band  accuracy against the person's size in network pixels (human
                                labels); --record writes the curve and band into the cards
    python -m bench adaptive_scale  the height that follows the people against fixed heights:
                                photos, video, speed, peers in the same run
    python -m bench all         every section, written up whole in docs/BENCHMARKS.md

`python -m bench NAME --help` lists a section's options; every section takes --json FILE.

A section is a module that provides TITLE (its heading in docs/BENCHMARKS.md),
add_arguments(parser) (its options, each with the default that `all` runs),
run(args) -> figures (plain JSON values; it prints them as it goes) and
section(figures, out) -> Markdown lines (its part of the report; plots go into the folder
`out`). It may provide unavailable() -> why it cannot run here, or None.
"""

import json
import sys

from .sections import SECTIONS, section_module, section_parser


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return
    name, rest = argv[0], argv[1:]
    if name == "all":
        from .report import main as report
        return report(rest)
    if name not in SECTIONS:
        raise SystemExit(f"unknown benchmark {name!r}; expected one of "
                         f"{', '.join([*SECTIONS, 'all'])}")
    module = section_module(name)
    args = section_parser(name, module).parse_args(rest)
    why = getattr(module, "unavailable", lambda: None)()
    if why:
        raise SystemExit(f"{name} cannot run here: {why}")
    figures = module.run(args)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])

"""Is the default decoder slower end to end than OpenPose's rules (DecoderOptions.openpose())?

    python -m bench.experiments.decoder_speed [--rounds 3] [--json F]

Both track the same 150 frames of vtest.avi with Model I-B at height 368 on the CPU provider,
taking turns for `rounds` rounds (so that a change in the machine's load falls on both), as
`python -m bench e2e` measures a run: mean ms per frame of each stage, and fps.

Found (docs/decoder_speed.json, 2026-12-17, 2-core Xeon with AMX, quiet machine): the decoder
takes 0.55-0.56 ms a frame against 0.53-0.60 for OpenPose's rules, of a 102-106 ms frame; the
whole frame's rate (9.46-9.54 fps against 9.48-9.80) moves with the network step's own spread
(96.9-100.5 ms), not with the decoder. The default is no slower.
"""

import argparse
import json
from pathlib import Path

from bench.common import VTEST, default_model
from bench.e2e import measure
from staf_deploy.poses import DecoderOptions

VARIANTS = {"default decoder": None, "OpenPose's rules": DecoderOptions.openpose()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = {name: [] for name in VARIANTS}
    for _ in range(args.rounds):
        for name, decoder in VARIANTS.items():
            row = measure(default_model(), VTEST, 150, 5, 368, decoder)
            rows[name].append(row)
            print(f"{name:<18} {row['fps']:5.2f} fps, decoder {row['decoder_ms']:5.2f} ms, "
                  f"network {row['network_ms']:6.1f} ms, total {row['total_ms']:6.1f} ms",
                  flush=True)
    best = {name: max(runs, key=lambda r: r["fps"]) for name, runs in rows.items()}
    for name, row in best.items():
        print(f"best of {args.rounds}: {name:<18} {row['fps']:5.2f} fps, decoder "
              f"{row['decoder_ms']:5.2f} ms per frame")
    if args.json:
        args.json.write_text(json.dumps({"rounds": rows, "best": best}, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""The sections of `python -m bench`, each a module with the interface bench/__main__.py's
docstring describes."""

import argparse
import importlib
from pathlib import Path

# In the order `all` runs them: precision before engines, whose table shows the accuracy check
# recorded in the cards.
SECTIONS = {"latency": "bench.latency", "e2e": "bench.e2e", "decoder": "bench.decoder",
            "framerate": "bench.framerate", "heldout": "bench.heldout",
            "memory": "bench.memory", "live": "bench.live",
            "precision": "bench.precision", "engines": "bench.engines",
            "labelled": "bench.labelled", "stride": "bench.stride", "peers": "bench.peers",
            "scale_band": "bench.scale_band", "adaptive_scale": "bench.adaptive_scale"}
INTERFACE = ("TITLE", "add_arguments", "run", "section")


def section_module(name):
    module = importlib.import_module(SECTIONS[name])
    missing = [attribute for attribute in INTERFACE if not hasattr(module, attribute)]
    if missing:
        raise SystemExit(f"{SECTIONS[name]} does not provide {', '.join(missing)} yet "
                         "(see python -m bench --help)")
    return module


def section_parser(name, module):
    parser = argparse.ArgumentParser(prog=f"python -m bench {name}", description=module.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    parser.add_argument("--json", type=Path, help="also save the figures here")
    return parser

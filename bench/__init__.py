"""STAF's benchmarks, as one tool: `python -m bench NAME` from the repository root (see
bench/__main__.py). Finished one-off experiments are kept, frozen, in bench/experiments/."""

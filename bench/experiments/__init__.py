"""Finished one-off experiments, frozen: each module's docstring says what it asked and what it
found. They are not sections of `python -m bench`; run one, where its inputs are at hand, as
`python -m bench.experiments.NAME` from the repository root."""

"""One bare `session.run` step of a step graph, as these experiments measured it (the
benchmarks time NetworkStep's own call instead: bench/common.py's step_times)."""

from staf_deploy.card import FIELD_NAMES


def run_step(session, card, frame, state):
    """(fields, next state) of one step on a frame already at the network input size, the
    state in card.state's order."""
    outputs = list(FIELD_NAMES) + [spec.output for spec in card.state]
    result = session.run(outputs, {"image": frame[None],
                                   **{spec.input: s for spec, s in zip(card.state, state)}})
    return result[:len(FIELD_NAMES)], result[len(FIELD_NAMES):]

"""STAF runtime: online multi-person 2D pose tracking with Spatio-Temporal Affinity Fields."""


def __getattr__(name):
    # Lazy, so that `import staf_deploy.skeletons` stays free of onnxruntime and numba.
    if name in ("Tracker", "TrackOptions"):
        from . import pipeline
        return getattr(pipeline, name)
    raise AttributeError(name)

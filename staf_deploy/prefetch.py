"""Decode the next frames in a thread while the network runs on the current one.

OpenCV's decoder and onnxruntime both release the GIL, so reading ahead hides the decode time
behind the network step. The queue is short, so memory stays a few frames.
"""

import queue
import threading

_END = object()


def prefetched(items, depth=2):
    """Yield what `items` yields, produced by a background thread up to `depth` ahead; an
    exception raised while producing is raised here, at the item where it happened."""
    ready = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def offer(entry):
        """Put unless the consumer has stopped; False once it has."""
        while not stop.is_set():
            try:
                ready.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce():
        try:
            for item in items:
                if not offer((item, None)):
                    return
            offer((_END, None))
        except BaseException as error:  # handed to the consumer, raised there
            offer((_END, error))

    thread = threading.Thread(target=produce, name="frame-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, error = ready.get()
            if error is not None:
                raise error
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        thread.join()

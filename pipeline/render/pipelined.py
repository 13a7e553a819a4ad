"""Two stages of a frame stream side by side: this thread produces, a second one consumes.

The preview's frames are drawn where the OpenGL context lives (this thread) while a worker thread
encodes the ones already drawn (H.264, GIF and sprite frames). The encoders' C code and numpy
release the GIL, so on two cores drawing and encoding overlap instead of taking turns.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")

# Items in flight between the two threads: one chunk of drawing (8 frames) can wait while the
# next is drawn, so at most about two chunks' images (some 22 MB each at 512²) are alive.
DEPTH = 8
_END = object()


class _ProducerFailed(Exception):
    """Raised inside the consumer's iterator when the producer stopped with an error."""


def run_pipelined(items: Iterable[Item], consume: Callable[[Iterator[Item]], Result],
                  depth: int = DEPTH) -> Result:
    """``consume(iterator over items)`` in a worker thread while this thread iterates ``items``.

    Returns what ``consume`` returns. An error in either stage stops both: the consumer's error
    is raised here (the producer stops feeding it); the producer's is raised after the consumer
    has seen its iterator fail (so it can clean up, e.g. remove a half-written file).
    """
    handoff: queue.Queue = queue.Queue(maxsize=depth)
    consumer_done = threading.Event()
    outcome: dict[str, object] = {}

    def feed() -> Iterator[Item]:
        while True:
            item = handoff.get()
            if item is _END:
                return
            if isinstance(item, _ProducerFailed):
                raise item
            yield item

    def run_consumer() -> None:
        try:
            outcome["result"] = consume(feed())
        except BaseException as exc:  # handed to the producer's thread, raised there
            outcome["error"] = exc
        finally:
            consumer_done.set()

    worker = threading.Thread(target=run_consumer, name="preview-encoder", daemon=True)
    worker.start()
    try:
        for item in items:
            if not _hand_over(handoff, item, consumer_done):
                break                                   # the consumer stopped: its outcome decides
        _hand_over(handoff, _END, consumer_done)
    except BaseException as exc:
        _hand_over(handoff, _ProducerFailed(repr(exc)), consumer_done)
        worker.join()
        raise
    finally:
        close = getattr(items, "close", None)           # a generator frees what it holds now
        if close is not None:
            close()
    worker.join()
    if "error" in outcome:
        raise outcome["error"]  # type: ignore[misc]
    return outcome["result"]  # type: ignore[return-value]


def _hand_over(handoff: queue.Queue, item: object, consumer_done: threading.Event) -> bool:
    """Put ``item`` on the queue, waiting while it is full; False if the consumer has stopped."""
    while not consumer_done.is_set():
        try:
            handoff.put(item, timeout=0.05)
            return True
        except queue.Full:
            continue
    return False

"""`sketch2motion` with the worker's stages replaced by `tests.worker.fake_stages`:

    python -m tests.worker.fake_worker worker --queues cpu ...

for tests of a real deployment (processes, broker, database) that need no pipeline work.

A wedged consumer can be injected: with ``FAKE_WEDGE_FILE`` set, the worker's main process
looks for that file every 0.2 s from its event loop; once it appears (a fake stage with the
prompt "wedge-consumer" creates it), the main process deletes it and its event loop blocks for
good, as the consumer did after the broker restarts of the soak runs: the process lives on, no
task is taken and no control ping is answered. The next worker starts healthy.
"""

from __future__ import annotations

import logging
import os
import threading

from celery.signals import worker_ready

from pipeline.cli import main
from tests.worker import fake_stages
from worker.execution import use_stages

log = logging.getLogger(__name__)


@worker_ready.connect
def _wedge_on_request(sender=None, **_) -> None:
    trigger = os.environ.get("FAKE_WEDGE_FILE")
    if not trigger or getattr(sender, "hub", None) is None:
        return

    def maybe_wedge() -> None:
        try:
            os.unlink(trigger)
        except FileNotFoundError:
            return
        log.warning("fake wedge: the consumer's event loop stops here")
        threading.Event().wait()

    sender.hub.call_repeatedly(0.2, maybe_wedge)


if __name__ == "__main__":
    use_stages(fake_stages)
    main()

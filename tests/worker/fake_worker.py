"""`sketch2motion` with the worker's stages replaced by `tests.worker.fake_stages`:

    python -m tests.worker.fake_worker worker --queues cpu ...

for tests of a real deployment (processes, broker, database) that need no pipeline work.
"""

from __future__ import annotations

from pipeline.cli import main
from tests.worker import fake_stages
from worker.execution import use_stages

if __name__ == "__main__":
    use_stages(fake_stages)
    main()

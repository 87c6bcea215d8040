"""Suite-wide set-up: SB3's default log folder goes into a temp folder removed after the run.

SB3 creates ``$TMPDIR/SB3-<date>`` for every model built without a logger of its own (the
tests that call ``PPO(...)`` directly); ``SB3_LOGDIR`` points those at one folder of this run.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True, scope="session")
def _sb3_log_folder() -> Iterator[None]:
    folder = tempfile.mkdtemp(prefix="swarm-env-tests-sb3-")
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = folder
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("SB3_LOGDIR", None)
        else:
            os.environ["SB3_LOGDIR"] = previous
        shutil.rmtree(folder, ignore_errors=True)

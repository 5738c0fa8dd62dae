"""Environment variables for a block of code: this process's, and those of the processes it starts there."""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterator, Mapping


@contextmanager
def environ(values: Mapping[str, str]) -> Iterator[None]:
    """Each of ``values`` in ``os.environ`` within the block; afterwards every one of them as it was
    (a variable that was unset is unset again), however the block ends."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

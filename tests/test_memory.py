"""experiments.sweep.memory: glibc's allocator keeps freed blocks for the next run."""

from __future__ import annotations

import ctypes
import sys

import pytest

from experiments.sweep import memory


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_the_thresholds_are_set_on_glibc() -> None:
    try:
        glibc = hasattr(ctypes.CDLL("libc.so.6"), "mallopt")
    except OSError:
        glibc = False
    assert memory.keep_freed_memory() is glibc  # another C library: left alone


def test_elsewhere_nothing_is_set(monkeypatch) -> None:
    monkeypatch.setattr(sys, "platform", "darwin")
    assert memory.keep_freed_memory() is False

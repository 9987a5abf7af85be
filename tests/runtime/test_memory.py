"""The service's heap hands its free pages back (backend.core.memory; issue 31's soak)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from backend.core import memory

pytestmark = pytest.mark.skipif(memory._LIBC is None, reason="glibc's allocator only")


def test_a_trim_gives_back_what_freed_blocks_left_in_the_heap() -> None:
    """Blocks freed among blocks still held leave holes the heap keeps (RSS stays up); the trim
    returns their pages. In a process of its own: the figures are its RSS."""
    code = textwrap.dedent(
        """
        from backend.core.memory import release_free_memory
        def rss():
            for line in open("/proc/self/status"):
                if line.startswith("RssAnon"):
                    return int(line.split()[1]) / 1024
        base = rss()
        blocks = [bytearray(2000) for _ in range(60_000)]  # ~120 MB of malloc'd blocks
        held = blocks[::50]  # every 50th stays: the heap cannot shrink from its top
        del blocks
        before = rss()
        assert release_free_memory(now=1e9)
        after = rss()
        print(base, before, after, len(held))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    base, before, after = (float(x) for x in out[:3])
    assert before - base > 80, (base, before)  # the holes are still resident
    assert before - after > 60, (before, after)  # the trim gave most of them back


def test_the_trims_are_spaced_and_an_operators_arena_setting_wins(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(memory, "_last_trim", 0.0)
    assert memory.release_free_memory(now=1000.0)
    assert not memory.release_free_memory(now=1000.0 + memory.TRIM_EVERY_S / 2)
    assert memory.release_free_memory(now=1000.0 + memory.TRIM_EVERY_S)
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    assert not memory.limit_arenas()

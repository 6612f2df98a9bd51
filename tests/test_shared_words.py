"""The shared block's u64 words (host.server_process.load_word / store_word): read and written
whole between processes. struct's "<Q" moves them byte by byte, and a reader in another process
saw 0 in 2 % of its reads of a word being counted up: a Modbus read answered 06 (busy) as if no
scan had published, once in some 100000 requests (session 15)."""

import multiprocessing as mp
import time
from multiprocessing import shared_memory

from host.server_process import (begin_write, consistent, end_write, load_word, load_words,
                                 published, store_word)

START = 0x00FF_FFFF_FFF0     # every byte of the word changes as it counts past here


def _count_up(name: str, seconds: float) -> None:
    shm = shared_memory.SharedMemory(name=name)
    try:
        v = START
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for _ in range(1000):
                v += 1
                store_word(shm.buf, 1, v)
    finally:
        shm.close()


def test_a_word_counted_up_in_another_process_is_never_read_torn():
    shm = shared_memory.SharedMemory(create=True, size=64)
    try:
        store_word(shm.buf, 1, START)
        p = mp.get_context("spawn").Process(target=_count_up, args=(shm.name, 1.5))
        p.start()
        last, reads, torn = START, 0, []
        while p.is_alive() or reads == 0:
            v = load_word(shm.buf, 1)
            reads += 1
            if v < last:
                torn.append((last, v))
            last = v
        p.join(10)
        assert p.exitcode == 0
        assert last > START + 1000        # it did count up while we read
        assert not torn[:5], f"{len(torn)} of {reads} reads went backwards"
    finally:
        shm.close()
        shm.unlink()


def test_the_sequence_lock_words():
    buf = bytearray(64)
    mv = memoryview(buf)
    end_write(mv, begin_write(mv, 0))          # the driver's own publication when it opens
    assert not published(mv)                   # no scan yet: a server answers busy
    seq = begin_write(mv, 7)
    assert load_word(mv, 0) == seq + 1 and load_word(mv, 1) == 7      # odd: being written
    end_write(mv, seq)
    assert load_word(mv, 0) == seq + 2 and published(mv)
    store_word(mv, 5, 2**64 - 1)
    assert load_words(mv, 8) == (seq + 2, 7, 0, 0, 0, 2**64 - 1, 0, 0)
    assert consistent(mv, lambda: load_word(mv, 1)) == 7
